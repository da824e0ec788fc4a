"""Magnitude checks (finite but absurd parameters are refused) and states far from every cluster."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import DataFormatError, ModelFormatError
from dbnoil.expert.checks import (
    FAR_MAHALANOBIS,
    MAX_PARAMETER,
    MAX_SPECTRAL_RADIUS,
    check_magnitudes,
    expert_arrays,
    far_state_note,
    magnitude_problems,
    nearest_mahalanobis,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def expert():
    return dbnoil.ExpertDBN.load(REPO / "models" / "expert_default.npz")


def small(A=None, covariance=1.0, means_scale=1.0, noise=None):
    means = means_scale * np.array([[0.0, 0, 1, 0], [10.0, 0, 0, 1], [0.0, 10, -1, 0]])
    covs = np.stack([covariance * np.eye(4)] * 3)
    T = np.full((3, 3), 1 / 3)
    return dbnoil.ExpertDBN.from_parameters(means, covs, T, A=A, process_noise=noise)


def test_fitted_and_hand_made_models_pass(expert):
    check_magnitudes(expert)
    check_magnitudes(small())
    assert magnitude_problems(expert_arrays(expert), expert.dt) == []
    assert set(expert_arrays(expert)) >= {"dynamics/A", "emission/covariances", "training/labels"}


@pytest.mark.parametrize(
    ("name", "change", "words"),
    [
        ("dynamics/A", lambda a: a * 1e300, "dynamics/A has entries of magnitude 1e+300"),
        ("dynamics/A", lambda a: 2.0 * np.eye(len(a)), "spectral radius 2"),
        ("emission/means", lambda a: a + 1e60, "emission/means"),
        ("dynamics/inputs", lambda a: a * 1e55, "dynamics/inputs"),
        ("emission/covariances", lambda a: a * 1e-200, "eigenvalues"),
        ("dynamics/noise", lambda a: a * 1e60, "dynamics/noise"),
        ("observation/R", lambda a: a * 1e-120, "observation/R has eigenvalues"),
        ("training/generalized_states", lambda a: a * 1e100, "training/generalized_states"),
        ("dynamics/B", lambda a: a * np.nan, "non-finite"),
    ],
)
def test_absurd_parameters_are_named(expert, name, change, words):
    arrays = expert_arrays(expert)
    arrays[name] = change(arrays[name])
    with pytest.raises(ModelFormatError, match=r"^m\.npz: ") as info:
        check_magnitudes(arrays, path="m.npz")
    assert words in str(info.value)
    assert info.value.path == "m.npz"


def test_dt_bounds():
    assert magnitude_problems({}, 0.5) == []
    assert "dt" in magnitude_problems({}, 1e-9)[0]
    assert "dt" in magnitude_problems({}, float("inf"))[0]


def _queries_finite(model, x, k) -> bool:
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            pred = model.predict(x, 0, k)
            post = model.cluster_posterior(x)
        except (DataFormatError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            return False
        g = pred.gaussian
        return bool(
            np.isfinite(g.mean).all() and np.isfinite(g.cov).all() and np.isfinite(post).all()
        )


def test_the_bounds_are_where_queries_stop_being_finite():
    """Independent of the checker: at the bounds every query is finite, far beyond it is not."""
    x = np.array([1.0, 2.0, 0.5, -0.5])
    k = 10_000  # the CLI's largest horizon
    at_bound = small(A=MAX_SPECTRAL_RADIUS * np.eye(4))
    check_magnitudes(at_bound)
    assert _queries_finite(at_bound, x, k)
    beyond = small(A=1.2 * np.eye(4))
    with pytest.raises(ModelFormatError, match="spectral radius"):
        check_magnitudes(beyond)
    assert not _queries_finite(beyond, x, k)
    huge = small(A=np.full((4, 4), 1e300) * np.eye(4))
    with pytest.raises(ModelFormatError, match="dynamics/A"):
        check_magnitudes(huge)
    assert not _queries_finite(huge, x, 2)
    wide = small(means_scale=MAX_PARAMETER / 10)
    check_magnitudes(wide)
    assert _queries_finite(wide, x * MAX_PARAMETER / 10, 5)


# ----------------------------------------------------------------- far states
def test_nearest_mahalanobis_against_brute_force(expert):
    rng = np.random.default_rng(3)
    xs = rng.normal(0, 10, (20, 4))
    ref = [
        min(
            float(np.sqrt((x - m) @ np.linalg.solve(c, x - m)))
            for m, c in zip(expert.means, expert.covariances, strict=True)
        )
        for x in xs
    ]
    np.testing.assert_allclose(nearest_mahalanobis(expert, xs), ref, rtol=1e-9)
    assert nearest_mahalanobis(expert, xs[0]) == pytest.approx(ref[0])
    # far away: exact rescaling keeps it finite where the squares would overflow
    far = np.array([1e200, 0.0, 0.0, 0.0])
    assert np.isfinite(nearest_mahalanobis(expert, far))
    assert nearest_mahalanobis(expert, far) > 1e199


def test_far_state_note_names_both_clusters(expert):
    assert far_state_note(expert, expert.means[3]) is None
    note = far_state_note(expert, np.array([1e308, 1e308, 0.0, 0.0]))
    assert note is not None and "far from every cluster" in note
    act = int(expert.activated_cluster(np.array([1e308, 1e308, 0.0, 0.0])))
    assert f"activated cluster (eq. (5), nearest centroid) {act}" in note
    assert FAR_MAHALANOBIS == pytest.approx(37.64, abs=0.01)


def test_check_near_clusters_raises_for_far_states_only(expert):
    from dbnoil.expert.checks import check_near_clusters

    check_near_clusters(expert, expert.means)  # every centroid is near itself
    states = np.vstack([expert.means[:2], [[1e308, 1e308, 0.0, 0.0]]])
    with pytest.raises(DataFormatError, match=r"x\[2\]: the state is far from every cluster"):
        check_near_clusters(expert, states)
    with pytest.raises(DataFormatError, match=r"the limit is 0\.001"):
        check_near_clusters(expert, expert.means[0] + 1.0, max_distance=1e-3)


def test_cli_query_flags_far_states(expert, capsys):
    from dbnoil.cli import main

    model = str(REPO / "models" / "expert_default.npz")
    assert (
        main(["query", model, "--state", "1e308,1e308,0,0", "--state", "1,2,0.5,0", "--json"]) == 0
    )
    far, near = json.loads(capsys.readouterr().out)
    assert far["far_from_every_cluster"] is True and "posterior mode" in far["note"]
    assert near["far_from_every_cluster"] is False and "note" not in near
    assert main(["query", model, "--state", "1e308,1e308,0,0"]) == 0
    assert "note: the state is far from every cluster" in capsys.readouterr().out


def test_the_expert_loader_refuses_absurd_magnitudes(tmp_path):
    model = small(A=np.eye(4) * 1e300)
    path = tmp_path / "absurd.npz"
    model.save(path)
    with pytest.raises(ModelFormatError, match="dynamics/A"):
        dbnoil.ExpertDBN.load(path)
