import warnings

import jax
import pytest
from problems import reference_linear_response

import jaxlattice  # noqa: F401  (float64 on)

jax.config.update("jax_enable_x64", True)
warnings.filterwarnings("ignore", category=DeprecationWarning, module="jaxopt")


@pytest.fixture
def ref_solve():
    return reference_linear_response
