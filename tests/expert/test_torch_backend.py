"""backend="torch" gives the numpy backend's results (to 1e-9), on CPU."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ConfigError
from dbnoil.expert.fitting import refine


def model_and_sequences(seed: int = 0):
    rng = np.random.default_rng(seed)
    M, D = 4, 4
    means = rng.normal(0, 2, (M, D))
    G = rng.normal(0, 0.5, (M, D, D))
    covs = G @ np.swapaxes(G, 1, 2) + 0.5 * np.eye(D)
    Gq = rng.normal(0, 0.3, (M, D, D))
    model = dbnoil.ExpertDBN.from_parameters(
        means,
        covs,
        rng.dirichlet(np.ones(M) * 2, size=M),
        initial_probabilities=rng.dirichlet(np.ones(M)),
        process_noise=Gq @ np.swapaxes(Gq, 1, 2) + 0.2 * np.eye(D),
        A=0.9 * np.eye(D),
    )
    seqs = [model.sample(n, seed=n).states[0] for n in (1, 12, 5, 30)]
    return model, seqs


def test_missing_torch_names_the_install_command(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch -> ImportError
    model, seqs = model_and_sequences()
    with pytest.raises(ConfigError, match=r"pip install torch==2\.13\.0"):
        model.smooth_clusters(seqs, backend="torch")
    with pytest.raises(ConfigError, match="torch"):
        refine(model, seqs, iterations=1, validation=None, backend="torch")


needs_torch = pytest.mark.skipif(
    importlib.util.find_spec("torch") is None,
    reason="torch is not installed (pip install torch==2.13.0)",
)


@needs_torch
@pytest.mark.parametrize("kind", ["hmm", "switching"])
def test_every_batched_query_matches_numpy(kind) -> None:
    model, seqs = model_and_sequences(1)
    for query in ("smooth_clusters", "filter_clusters", "most_likely_clusters", "log_likelihood"):
        ours = getattr(model, query)(seqs, view=kind, initial="prior")
        theirs = getattr(model, query)(seqs, view=kind, initial="prior", backend="torch")
        for a, b in zip(ours, theirs, strict=True):
            if query == "log_likelihood":
                np.testing.assert_allclose(b, a, rtol=1e-9)
            elif query == "most_likely_clusters":
                np.testing.assert_array_equal(b.path, a.path)
                np.testing.assert_allclose(b.log_probability, a.log_probability, rtol=1e-9)
            else:
                np.testing.assert_allclose(b.posteriors, a.posteriors, atol=1e-9)
                np.testing.assert_allclose(b.log_likelihood, a.log_likelihood, rtol=1e-9)
                np.testing.assert_allclose(b.step_log_likelihood, a.step_log_likelihood, atol=1e-9)


@needs_torch
@pytest.mark.parametrize("kind", ["hmm", "switching"])
def test_em_with_torch_matches_numpy(kind) -> None:
    model, seqs = model_and_sequences(2)
    a = refine(model, seqs, iterations=3, view=kind, validation=seqs[:2])
    b = refine(model, seqs, iterations=3, view=kind, validation=seqs[:2], backend="torch")
    np.testing.assert_allclose(b.log_likelihood, a.log_likelihood, rtol=1e-9)
    np.testing.assert_allclose(b.validation_log_likelihood, a.validation_log_likelihood, rtol=1e-9)
    np.testing.assert_allclose(b.expert.transition_matrix, a.expert.transition_matrix, atol=1e-9)
    np.testing.assert_allclose(b.expert.covariances, a.expert.covariances, atol=1e-9)
    np.testing.assert_allclose(b.expert.dynamics.noise, a.expert.dynamics.noise, atol=1e-9)


@needs_torch
def test_torch_options() -> None:
    import torch

    from dbnoil.expert import sequence

    model, seqs = model_and_sequences(3)
    params = model.params
    f32 = sequence.log_likelihood(params, seqs, backend="torch", dtype=torch.float32)
    f64 = sequence.log_likelihood(params, seqs, backend="torch", device="cpu")
    np.testing.assert_allclose(f32, f64, rtol=1e-4)
    with pytest.raises(ConfigError, match="dtype"):
        sequence.log_likelihood(params, seqs, backend="torch", dtype="int8")
    with pytest.raises(ConfigError, match="device"):
        sequence.log_likelihood(params, seqs, backend="torch", device="no-such-device")
    with pytest.raises(ConfigError, match="backend='torch'"):
        sequence.log_likelihood(params, seqs, device="cpu")
