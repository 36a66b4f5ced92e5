"""Correlated data: a covariance matrix given with the CSV (the residuals are whitened by
it), and per-realisation curves (a ``realisation`` column: the uncertainties come from a
bootstrap over the realisations, ``uncertainty_scaling = "bootstrap"``)."""

import numpy as np
import pytest

import jaxlattice.continuum as jc
from jaxlattice.fitting import data, fit, load_curves, make_model

X = np.linspace(-12.0, 12.0, 41)


def _kernel(x, ell=1.5):
    return np.exp(-np.subtract.outer(x, x) ** 2 / (2 * ell**2))


def _profile(h=6.0, k=2.0):
    return np.asarray(jc.anisotropic_floor_profile(X, h, k, w=1.0))


def test_covariance_file_whitens_the_residuals(tmp_path):
    """Noise drawn with a known smooth covariance (1 % of the peak, correlation length
    1.5 d): with the covariance file the fit's chi2/dof is ~1 and K2/K1 within 2 sigma; the
    same data read as independent points claim a sigma much too small (the ~41 points carry
    the information of far fewer independent ones)."""
    p = _profile()
    C = (0.01 * p.max()) ** 2 * (_kernel(X) + 1e-6 * np.eye(X.size))
    rng = np.random.default_rng(12)
    y = p + np.linalg.cholesky(C) @ rng.normal(size=X.size)
    rows = "\n".join(f"{a:.10g},{b:.10g},{e:.10g}" for a, b, e in
                     zip(X, y, np.sqrt(np.diag(C)), strict=True))
    np.savetxt(tmp_path / "cov.csv", C, delimiter=",")
    (tmp_path / "d.csv").write_text(f"# source: synthetic test\n# h: 6\n# w: 1\n"
                                    f"# covariance: cov.csv\nx,stress,error\n{rows}\n")
    (tmp_path / "plain.csv").write_text(f"# source: synthetic test\n# h: 6\n# w: 1\n"
                                        f"x,stress,error\n{rows}\n")
    (c,) = load_curves(tmp_path / "d.csv")
    np.testing.assert_allclose(c.covariance, C, rtol=1e-12)
    m = make_model("anisotropy", "continuum")
    with pytest.warns(UserWarning):  # the model-error note of the continuum
        res = fit([c], m)
    k, s = float(res.params["k_ratio"]), float(res.uncertainty["k_ratio"])
    print(f"with covariance: K2/K1 {k:.4f} +- {s:.4f}, chi2/dof {res.chi2_dof:.3f}")
    assert res.status == "converged" and abs(k - 2.0) < 2 * s
    assert 0.5 <= res.chi2_dof <= 2.0
    (plain,) = load_curves(tmp_path / "plain.csv")
    with pytest.warns(UserWarning):
        r0 = fit([plain], m)
    s0 = float(r0.uncertainty["k_ratio"])
    print(f"as independent points: sigma {s0:.4f}, chi2/dof {r0.chi2_dof:.3f}")
    assert s0 < s / 1.5
    # the result's residuals are the whitened ones: their squares sum to chi2
    assert float(np.sum(res.residuals[0] ** 2)) == pytest.approx(float(res.chi2), rel=1e-9)


def test_realisations_give_a_bootstrap(tmp_path):
    """Eight per-packing curves with smooth (correlated) noise: the curve is their mean,
    its errors their scatter / sqrt(8), and the uncertainty a bootstrap over them -- larger
    than the independent-point sigma, which ignores the correlation."""
    p = _profile()
    rng = np.random.default_rng(3)
    K = _kernel(X)
    K /= K.sum(1, keepdims=True)
    real = p + rng.normal(0.0, 0.03 * p.max(), (8, X.size)) @ K.T
    lines = [f"{a:.10g},{v:.10g},{r}" for r, curve in enumerate(real)
             for a, v in zip(X, curve, strict=True)]
    (tmp_path / "r.csv").write_text("# source: synthetic test\n# h: 6\n# w: 1\n"
                                    "x,stress,realisation\n" + "\n".join(lines) + "\n")
    (c,) = load_curves(tmp_path / "r.csv")
    assert c.realisations.shape == (8, X.size)
    np.testing.assert_allclose(c.stress, real.mean(0), rtol=1e-7)
    np.testing.assert_allclose(c.error, real.std(0, ddof=1) / np.sqrt(8), rtol=1e-6)
    m = make_model("anisotropy", "continuum", nuisance=("amplitude", "shift"))
    with pytest.warns(UserWarning):
        boot = fit([c], m)
    with pytest.warns(UserWarning):
        plain = fit([c], m, bootstrap=0)
    kb, sb = float(boot.params["k_ratio"]), float(boot.uncertainty["k_ratio"])
    sp = float(plain.uncertainty["k_ratio"])
    print(f"bootstrap sigma {sb:.4f}, independent-point sigma {sp:.4f}, K2/K1 {kb:.4f}")
    assert boot.uncertainty_scaling == "bootstrap" and plain.uncertainty_scaling == "none"
    assert "bootstrap" in boot.message and "50 resamples" in boot.message
    assert sb > sp
    assert abs(kb - 2.0) < 3 * sb


@pytest.mark.parametrize("extra, files, match", [
    ("# covariance: missing.csv\n", {}, r"line 4: covariance file 'missing\.csv' not found"),
    ("# covariance: c.csv\n", {"c.csv": "1,0\n0,1\n"}, r"is 2 x 2; the data have 3 rows"),
    ("# covariance: c.csv\n", {"c.csv": "1,0,0\n0,1,0\n0,0,-1\n"},
     r"covariance must be positive definite"),
])
def test_bad_covariance_files(tmp_path, extra, files, match):
    for k, v in files.items():
        (tmp_path / k).write_text(v)
    (tmp_path / "d.csv").write_text("# source: s\n# h: 4\n# w: 1\n" + extra
                                    + "x,stress,error\n0,0.2,0.01\n1,0.1,0.01\n2,0.05,0.01\n")
    with pytest.raises(ValueError, match=match):
        load_curves(tmp_path / "d.csv")


def test_bad_realisations(tmp_path):
    (tmp_path / "a.csv").write_text("# source: s\n# h: 4\nx,stress,error,realisation\n"
                                    "0,0.2,0.01,0\n0,0.2,0.01,1\n")
    with pytest.raises(ValueError, match="drop the error column"):
        load_curves(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("# source: s\n# h: 4\nx,stress,realisation\n"
                                    "0,0.2,0\n1,0.1,0\n0,0.2,1\n2,0.1,1\n")
    with pytest.raises(ValueError, match=r"line 6: realisation 1 has other x"):
        load_curves(tmp_path / "b.csv")
    with pytest.raises(ValueError, match="realisations must have shape"):
        data.make_curve([0.0, 1.0], [1.0, 0.5], h=4.0, realisations=[[1.0, 0.5]])
