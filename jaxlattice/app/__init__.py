"""Applications built on the engine: the command line (:mod:`.cli`), the paper's
reproduction (:mod:`.paper`, :mod:`.paper_fields`), scene figures (:mod:`.figures`) and the
fitting command (:mod:`.fit_cli`) and the export of results to VTU / CSV / NPZ
(:mod:`.export`). The engine never imports them."""
