"""Uncertainty (hybrid_casadi/uncertainty.py): linear propagation J Sigma J^T and its check
against Monte Carlo of forward solves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hybrid_casadi as hc
from hybrid_casadi.batch import run_batch
from hybrid_casadi.uncertainty import monte_carlo, parse_uncertainty
from hybrid_casadi.validation import ProblemError

PAPER = "problems/paper.toml"
SIGMAS = {"tube.youngs_modulus": 1.0e6, "tube.tendons.0.angle": 0.01, "magnet.position": 5e-4,
          "magnet.remanence": 0.01}


def test_linear_propagation_is_j_sigma_jt():
    p = hc.load_problem(PAPER, {"tube.tendons.0.tension": 3.924})
    u = hc.propagate_uncertainty(p, SIGMAS)
    J = hc.jacobian(p, wrt="tube.youngs_modulus,tube.tendons.0.angle,magnet.position,magnet.remanence").matrix
    sig = np.array([1e6, 0.01, 5e-4, 5e-4, 5e-4, 0.01])
    cov = sum(np.outer(J[:3, k], J[:3, k]) * s**2 for k, s in enumerate(sig))  # sum of rank-one terms
    assert np.allclose(u["tip"]["covariance"], cov, rtol=1e-10, atol=1e-20)
    axes = np.asarray(u["tip"]["axes"])
    semi = np.asarray(u["tip"]["semi_axes"])
    assert np.allclose(axes @ np.diag(semi**2) @ axes.T, cov, atol=1e-16)
    assert u["tube_tip_proxy"]["sigma_xyz"][0] > 0


def test_uncertainty_file_errors():
    assert parse_uncertainty({"magnet.position": [1e-3, 2e-3, 0.0]}) == {
        "magnet.position[0]": 1e-3, "magnet.position[1]": 2e-3, "magnet.position[2]": 0.0}
    for raw, words in [({"tube.youngs_modulus": -1.0}, ">= 0"), ({"magnet.position": [1, 2]}, "3 components"),
                       ({}, "no standard deviations"), ({"tube": {"youngs_modulus": 1.0}}, "quote dotted")]:
        with pytest.raises(ProblemError, match=words):
            parse_uncertainty(raw)
    with pytest.raises(ProblemError, match="unknown parameter"):
        hc.propagate_uncertainty(hc.load_problem(PAPER), {"tube.colour": 1.0})


def test_cli_forward_and_batch_uncertainty(tmp_path, cli):
    unc = tmp_path / "u.toml"
    unc.write_text('"tube.youngs_modulus" = 1.0e6\n"magnet.position" = 5e-4\n')
    res = cli("forward", PAPER, "--set", "tube.tendons.0.tension=3.924", "--uncertainty", str(unc), "--json")
    assert res.returncode == 0, res.stderr
    u = json.loads(res.stdout)["uncertainty"]
    assert len(u["tip"]["semi_axes"]) == 3 and u["wrt"][0] == "tube.youngs_modulus [Pa]"
    batch = tmp_path / "b.toml"
    root = Path(__file__).resolve().parents[1]
    batch.write_text(f'base = "{root / PAPER}"\n[axes]\n"tube.tendons.0.tension" = [3.924]\n')
    summary = run_batch(batch, out_dir=tmp_path / "out", uncertainty=unc, progress=False)
    row = summary["rows"][0]
    text = (tmp_path / "out" / "cases.csv").read_text()
    assert "tip_sigma_x" in text.splitlines()[0]
    assert summary["records"][0]["uncertainty"]["tip"]["sigma_xyz"][0] == pytest.approx(u["tip"]["sigma_xyz"][0],
                                                                                      rel=1e-6)
    assert row["status"] == "solved"


def test_monte_carlo_on_a_local_dask_cluster():
    """12 samples as Dask tasks on a LocalCluster of 2 workers that monte_carlo starts and
    stops: the same per-sample outputs as the serial loop in this process (draws depend on the
    seed only; results back in draw order), and no worker process left afterwards."""
    import psutil

    p = hc.load_problem(PAPER, {"tube.tendons.0.tension": 3.924})
    before = {c.pid for c in psutil.Process().children(recursive=True)}
    mc = monte_carlo(p, SIGMAS, samples=12, seed=3, workers=2, per_task=3)
    assert mc["engine"] == {"engine": "DaskEngine", "scheduler": "local", "workers": 2}
    left = [c for c in psutil.Process().children(recursive=True) if c.pid not in before
            and "resource_tracker" not in " ".join(c.cmdline())]  # multiprocessing's, for life
    psutil.wait_procs(left, timeout=10)
    assert not [c for c in left if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    ref = monte_carlo(p, SIGMAS, samples=12, seed=3, workers=1, scheduler=None, per_task=5)
    assert ref["engine"]["engine"] == "SerialEngine" and mc["solved"] == ref["solved"] == 12
    assert np.abs(np.array(mc["values"]) - np.array(ref["values"])).max() < 1e-9  # m
    assert np.allclose(mc["tip"]["covariance"], np.cov(np.array(ref["values"])[:, :3].T), rtol=1e-5, atol=1e-16)


@pytest.mark.slow
@pytest.mark.parametrize("tension", [3.924, 13.734])
def test_linear_ellipsoid_agrees_with_monte_carlo(tension):
    """500 samples: the semi-axes of the 1-sigma tip and proxy ellipsoids within 10 % (the
    sample's own standard error is 3 %). An axis below 5 % of the largest is only reported:
    there the first-order term is so small that the second-order one (the curvature of the
    response, ~ sigma^2) dominates (docs/sensitivity.md)."""
    p = hc.load_problem(PAPER, {"tube.tendons.0.tension": tension})
    lin = hc.propagate_uncertainty(p, SIGMAS)
    mc = monte_carlo(p, SIGMAS, samples=500, seed=1, workers=2)
    assert mc["solved"] == 500
    for key in ("tip", "tube_tip_proxy"):
        a, b = np.asarray(lin[key]["semi_axes"]), np.asarray(mc[key]["semi_axes"])
        print(f"\n{tension} N {key}: linear {np.round(a * 1e3, 4)} mm, Monte Carlo {np.round(b * 1e3, 4)} mm")
        big = a > 0.05 * a.max()
        assert np.all(np.abs(b / a - 1)[big] < 0.10)


def test_batch_figure_ellipses_have_the_covariance_axes():
    """The 1-sigma ellipse drawn in each view: its semi-axes (the patch's own transform of the
    unit circle's points (1, 0) and (0, 1)) are the square roots of the eigenvalues of the
    view's 2x2 block of the 3x3 covariance, along its eigenvectors (closed form for a
    symmetric 2x2 here), times the stated factor; the legend says it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hybrid_casadi.plots.batch import _sigma_handles, draw_sigma_ellipses, sigma_factor

    A = np.array([[1.0, 0.3, -0.2], [0.0, 0.6, 0.4], [0.1, 0.0, 0.9]]) * 1e-3  # m
    cov = A @ A.T  # m^2
    tip, proxy = np.array([0.02, -0.01, 0.1]), np.array([0.015, -0.008, 0.095])
    rec = {"tip": tip.tolist(), "tube_tip_proxy": proxy.tolist(),
           "uncertainty": {"tip": {"covariance": cov.tolist()},
                           "tube_tip_proxy": {"covariance": (0.25 * cov).tolist()}}}
    factor = 5.0
    fig, ax = plt.subplots()
    # page axes (right, up) of each view: front = (y, x), side = (z, x)
    for view, (h, v) in (("front", (1, 0)), ("side", (2, 0))):
        patches = draw_sigma_ellipses(ax, rec, view, factor)
        assert [p.get_gid() for p in patches] == ["sigma_tip", "sigma_tube_tip_proxy"]
        for patch, c3, centre in zip(patches, (cov, 0.25 * cov), (tip, proxy), strict=True):
            a, b, c = c3[h, h], c3[h, v], c3[v, v]
            root = np.hypot(0.5 * (a - c), b)
            lam1, lam2 = 0.5 * (a + c) + root, 0.5 * (a + c) - root
            theta = 0.5 * np.arctan2(2 * b, a - c)
            major = np.array([np.cos(theta), np.sin(theta)]) * np.sqrt(lam1) * 1e3 * factor  # mm
            minor = np.array([-np.sin(theta), np.cos(theta)]) * np.sqrt(lam2) * 1e3 * factor
            pts = patch.get_patch_transform().transform([[0, 0], [1, 0], [0, 1]])
            assert np.allclose(pts[0], [centre[h] * 1e3, centre[v] * 1e3], atol=1e-12)
            d1, d2 = pts[1] - pts[0], pts[2] - pts[0]
            assert min(np.abs(d1 - major).max(), np.abs(d1 + major).max()) < 1e-9
            assert min(np.abs(d2 - minor).max(), np.abs(d2 + minor).max()) < 1e-9
    plt.close(fig)
    labels = [h.get_label() for h in _sigma_handles(5)]
    assert labels == ["tip 1-sigma, linear propagation, axes x5", "tube-tip proxy 1-sigma, linear propagation, axes x5"]
    assert "axes x" not in _sigma_handles(1)[0].get_label()
    # the factor: the median largest semi-axis to >= 3 % of the span, the largest <= 15 %
    big = np.sqrt(np.linalg.eigvalsh(cov).max()) * 1e3  # mm: the tip's; the proxy's is half
    nice = [1, 2, 5, 10, 20, 50, 100]
    median = np.median([big, big / 2])
    expected = min(next(f for f in nice if f * median >= 3.0), max(f for f in nice if f * big <= 15.0))
    assert sigma_factor([rec], 100.0) == expected
    assert sigma_factor([rec], 100.0 * 1e-3) == 1  # already large at the panel's scale
