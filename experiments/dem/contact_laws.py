"""Small LAMMPS packings, one per normal contact law of ``packing_network`` (``hertz``,
``hooke``), each with its own DEM floor response: the data the test
``tests/network/test_contact_laws.py`` checks the imported networks against.

NOT an experiment: a discrete-element simulation (LAMMPS, ``pair_style granular`` with the
``hertz`` or ``hooke`` normal law, frictionless, ``damping tsuji``), made with the protocol of
``experiments/dem/response.py`` (deposit under gravity, relax, load one surface grain with
two small amplitudes, record the floor forces): a polydisperse 2D packing of target height
6 d between frictionless plane walls 14 d apart (about 80 grains).

Writes ``jaxlattice/data/dem/<law>_h6.data`` (LAMMPS ``write_data``) and
``<law>_h6_response.csv`` (the floor forces unloaded and loaded, as
``<case>_h20_response.csv``), whole or not at all, and prints the CPU time.

    python experiments/dem/contact_laws.py            # both laws, about a minute of CPU each
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import response  # noqa: E402

#: kn per law (m g / d^2 for hertz, m g / d for hooke): overlaps of ~1e-3 d at the floor
KN = {"hertz": 1e6, "hooke": 1e4}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laws", nargs="+", default=list(KN), choices=list(KN))
    ap.add_argument("--height", type=float, default=6.0)
    ap.add_argument("--width", type=int, default=14)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default=os.path.join(ROOT, "jaxlattice", "data", "dem"))
    a = ap.parse_args(argv)
    lammps_mod = response.import_lammps()
    engine = response.engine_info(lammps_mod)
    date = dt.date.today().isoformat()
    for law in a.laws:
        args = response.build_parser().parse_args([
            "--law", law, "--kn", f"{KN[law]:g}", "--min-width", str(a.width),
            "--width-factor", "0", "--max-loads", "1", "--amps", "0.02", "0.04"])
        c0 = time.process_time()
        stem = os.path.join(a.out, f"{law}_h{a.height:g}")
        info = response.run_one(lammps_mod, "disordered", a.height, a.seed, args,
                                datafile_out=stem + ".data")
        ok = response.run_converged(info)
        pair = response.pair_coeff_args(response.case_params("disordered", args))
        eng = (f"LAMMPS {engine['lammps_version']} (PyPI lammps {engine['pypi_lammps']}, 1 MPI "
               f"rank); pair_style granular: {pair}")
        response.write_packing_response(stem + "_response.csv", info, eng, date)
        print(f"{law}: {info['n_grains']} grains, converged {ok}, CPU "
              f"{time.process_time() - c0:.1f} s (LAMMPS {info['cpu_s']:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
