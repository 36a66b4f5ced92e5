import os
import warnings

# The tests compile many small programs: XLA's LLVM backend at -O0 compiles them ~40 %
# faster (measured: 40 s -> 25 s for two gradient tests). It changes how the code is
# generated, not what is computed (XLA's CPU backend uses no fast-math; results agree with
# optimised code to rounding, ~1 ulp). Subprocesses started by tests inherit it.
_FAST_COMPILE = "--xla_backend_optimization_level=0"
if _FAST_COMPILE not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_FAST_COMPILE}".strip()

# no persistent compilation cache from the tests: the CLI switches it on in its process,
# and the suite runs the CLI in-process in two workers that would share one folder (a worker
# crashed with a segfault reading an entry of that folder). Subprocesses inherit it.
os.environ["JAXLATTICE_CACHE_DIR"] = "none"

import jax  # noqa: E402
import pytest  # noqa: E402
from problems import reference_linear_response  # noqa: E402

import jaxlattice  # noqa: F401, E402  (float64 on)

jax.config.update("jax_enable_x64", True)
warnings.filterwarnings("ignore", category=DeprecationWarning, module="jaxopt")


@pytest.fixture
def ref_solve():
    return reference_linear_response


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Every test module's compiled programs are dropped when it ends: each executable holds
    about three memory mappings, and a worker that runs half the suite (~2000 programs)
    otherwise passes the kernel's 65530 mappings per process, where XLA's compiler
    segfaults (measured: 4000 new mappings a minute per worker)."""
    yield
    jaxlattice.solvers.clear_caches(patterns=False, compiled=True)
