.venv/bin/python experiments/dem/response.py --heights 10 20 40 --reals-per-height 10:16,20:8,disordered:40:2,frictional:40:3,ordered:10:2,ordered:20:2,ordered:40:2 --resume
