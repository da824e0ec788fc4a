"""The expert DBN: construction by hand and by fitting, validation, graph, pgmpy export."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import dbnoil
from dbnoil.errors import ModelError
from dbnoil.expert import inspection, interop
from dbnoil.expert.cpds import (
    ClusterGaussianCPD,
    ConditionalLinearGaussianCPD,
    InitialCPD,
    LinearGaussianCPD,
    TransitionCPD,
)
from dbnoil.expert.dbn import ExpertDBN
from dbnoil.expert.fitting import fit_expert
from dbnoil.expert.inference import initial_distribution
from dbnoil.expert.params import ExpertParams


def two_cluster_cpds(**over):
    parts = {
        "initial": InitialCPD([0.5, 0.5]),
        "transition": TransitionCPD([[0.9, 0.1], [0.2, 0.8]]),
        "emission": ClusterGaussianCPD(
            np.array([[0.0, 0, 1, 0], [5, 0, 0, 1]]), np.stack([np.eye(4)] * 2)
        ),
        "dynamics": ConditionalLinearGaussianCPD(
            np.diag([1.0, 1, 0, 0]),
            np.vstack([0.5 * np.eye(2), np.eye(2)]),
            np.array([[1.0, 0], [0, 1]]),
            np.stack([0.1 * np.eye(4)] * 2),
        ),
        "observation": LinearGaussianCPD(
            np.hstack([np.eye(2), np.zeros((2, 2))]), 0.01 * np.eye(2)
        ),
    }
    parts.update(over)
    return parts


def test_build_from_cpds_like_pgmpy() -> None:
    model = ExpertDBN(**two_cluster_cpds(), dt=0.5)
    assert model.check_model()
    assert model.n_clusters == 2 and model.dim == 2
    assert model.get_cpds(("X", 1)) is model.dynamics
    assert model.get_cpds(("S", 1)) is model.transition
    np.testing.assert_allclose(model.dynamics.offsets, [[0.5, 0, 1, 0], [0, 0.5, 0, 1]])
    np.testing.assert_allclose(model.params.expected_dwell_time, [10.0, 5.0])
    np.testing.assert_allclose(model.params.offsets, model.dynamics.offsets)


def test_the_model_is_its_parameters_bundle() -> None:
    """ExpertDBN(params) gives the same model, and params holds the CPDs' own arrays."""
    model = ExpertDBN(**two_cluster_cpds(), dt=0.5, cluster_prior=[0.25, 0.75])
    p = model.params
    assert isinstance(p, ExpertParams)
    assert p.means is model.emission.means and p.A is model.dynamics.A
    assert p.dt == 0.5 and p.cluster_prior is model.cluster_prior
    again = ExpertDBN(p)
    assert again.equals(model) and again.params.dt == model.dt
    np.testing.assert_array_equal(again.cluster_prior, [0.25, 0.75])
    with pytest.raises(ModelError, match="either as an ExpertParams"):
        ExpertDBN(p, dt=0.5)
    with pytest.raises(ModelError, match=r"transition matrix|P\(S_t\+1"):
        ExpertDBN(p._replace(transition=np.array([[0.5, 0.2], [0.2, 0.8]])))


def test_expert_dbn_is_a_thin_object() -> None:
    """The class keeps the model methods users call; the rest lives in the modules of
    their concepts (at most about 25 methods, dunders included)."""
    methods = [
        name
        for name, value in vars(ExpertDBN).items()
        if callable(value) or isinstance(value, (property, classmethod, staticmethod))
    ]
    assert len(methods) <= 28, sorted(methods)


@pytest.mark.parametrize(
    ("name", "call"),
    [
        ("initial_distribution", lambda m: m.initial_distribution("prior")),
        ("most_likely_next_cluster", lambda m: m.most_likely_next_cluster(0, 2)),
        ("mean_velocities", lambda m: m.mean_velocities),
        ("expected_dwell_time", lambda m: m.expected_dwell_time),
        ("dwell_time", lambda m: m.dwell_time),
        ("transition_matrix_no_self", lambda m: m.transition_matrix_no_self),
        ("edges", lambda m: m.edges),
    ],
)
def test_the_moved_methods_still_work_with_a_deprecation_warning(name, call) -> None:
    model = ExpertDBN(**two_cluster_cpds(), dt=0.5)
    now = {
        "initial_distribution": lambda m: initial_distribution("prior", m.params),
        "most_likely_next_cluster": lambda m: int(np.argmax(m.next_cluster_distribution(0, 2))),
        "mean_velocities": lambda m: m.params.mean_velocities,
        "expected_dwell_time": lambda m: m.params.expected_dwell_time,
        "dwell_time": inspection.dwell_time,
        "transition_matrix_no_self": inspection.transition_matrix_no_self,
        "edges": lambda m: list(m.graph.edges),
    }[name]
    with pytest.warns(DeprecationWarning, match=f"ExpertDBN.{name}"):
        old = call(model)
    assert np.array_equal(np.asarray(old), np.asarray(now(model)))
    with pytest.raises(AttributeError, match="no attribute 'not_a_method'"):
        model.not_a_method  # noqa: B018


def test_graph_is_the_two_slice_template_of_fig1() -> None:
    model = ExpertDBN(**two_cluster_cpds(), dt=0.5)
    g = model.graph
    assert set(g.nodes) == {(n, t) for n in "SXZ" for t in (0, 1)}
    expected = {
        (("S", 0), ("X", 0)),
        (("X", 0), ("Z", 0)),
        (("S", 1), ("X", 1)),
        (("X", 1), ("Z", 1)),
        (("S", 0), ("S", 1)),
        (("X", 0), ("X", 1)),
    }
    assert set(g.edges) == expected
    # every node's CPD names the node's parents in the graph
    for node in g.nodes:
        cpd = g.nodes[node]["cpd"]
        parents = {(name, t + node[1] - cpd.variable[1]) for name, t in cpd.parents}
        assert parents == set(g.predecessors(node)), node


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"transition": TransitionCPD([[0.9, 0.2], [0.2, 0.8]])}, "row"),
        ({"initial": InitialCPD([0.7, 0.7])}, "sums to"),
        ({"initial": InitialCPD([0.2, 0.3, 0.5])}, "3 states"),
        (
            {"emission": ClusterGaussianCPD(np.zeros((2, 4)), np.stack([np.eye(4), -np.eye(4)]))},
            r"cluster covariance\[1\] is not positive definite",
        ),
        ({"observation": LinearGaussianCPD(np.eye(2, 3), 0.01 * np.eye(2))}, "H reads dimension 3"),
        (
            {"observation": LinearGaussianCPD(np.hstack([np.eye(2), np.zeros((2, 2))]), np.eye(3))},
            "R must be",
        ),
    ],
)
def test_check_model_names_what_is_wrong(override, message) -> None:
    with pytest.raises(ModelError, match=message):
        ExpertDBN(**two_cluster_cpds(**override), dt=0.5)


def test_check_model_reports_every_problem_at_once() -> None:
    parts = two_cluster_cpds(
        transition=TransitionCPD([[0.5, 0.2], [0.2, 0.8]]),
        emission=ClusterGaussianCPD(np.zeros((2, 4)), np.stack([np.eye(4), np.zeros((4, 4))])),
    )
    with pytest.raises(ModelError) as info:
        ExpertDBN(**parts, dt=0.5)
    assert "row(s) 0" in str(info.value) and "not positive definite" in str(info.value)


def test_wrong_cpd_types_and_dt() -> None:
    parts = two_cluster_cpds()
    parts["transition"] = parts["initial"]
    with pytest.raises(ModelError, match="TransitionCPD"):
        ExpertDBN(**parts, dt=0.5)
    with pytest.raises(ModelError, match="dt"):
        ExpertDBN(**two_cluster_cpds(), dt=-1.0)


@pytest.fixture(scope="module")
def expert() -> ExpertDBN:
    demos = dbnoil.simulate_demonstrations(60, seed=3)
    return fit_expert(demos, seed=3)


def test_fitted_expert_is_valid_and_consistent(expert: ExpertDBN) -> None:
    assert expert.check_model()
    tr = expert.training
    assert tr is not None
    M = expert.n_clusters
    assert tr.counts.sum() == tr.lengths.sum() == tr.labels.size
    np.testing.assert_allclose(expert.dynamics.inputs, expert.params.mean_velocities)
    np.testing.assert_allclose(expert.dynamics.B, np.vstack([0.5 * np.eye(2), np.eye(2)]))
    assert np.linalg.eigvalsh(expert.dynamics.noise).min() > 0
    assert inspection.dwell_time(expert).shape == (M,)
    np.testing.assert_allclose(expert.cluster_prior, tr.counts / tr.counts.sum())
    assert "config" in expert.metadata


def test_fitted_dynamics_predict_the_next_training_state(expert: ExpertDBN) -> None:
    """One-step predictions from the training data beat the null (no-motion) prediction."""
    tr = expert.training
    gs, labels = tr.generalized_states, tr.labels
    off = np.concatenate([[0], np.cumsum(tr.lengths)])
    idx = np.concatenate([np.arange(off[i], off[i + 1] - 1) for i in range(len(tr.lengths))])
    pred = expert.predict(gs[idx], labels[idx], 1)
    err_model = np.linalg.norm(pred.gaussian.mean[:, :2] - gs[idx + 1, :2], axis=1)
    err_null = np.linalg.norm(gs[idx, :2] - gs[idx + 1, :2], axis=1)
    assert np.median(err_model) < 0.5 * np.median(err_null)


def test_activated_cluster_of_training_states_is_mostly_their_label(expert: ExpertDBN) -> None:
    tr = expert.training
    act = expert.activated_cluster(tr.generalized_states)
    assert (act == tr.labels).mean() > 0.5


def test_to_pgmpy_exports_the_discrete_layer(expert: ExpertDBN) -> None:
    dbn = expert.to_pgmpy(initial="start")
    M = expert.n_clusters
    cpd1 = dbn.get_cpds(("S", 1))
    np.testing.assert_allclose(cpd1.get_values(), expert.transition_matrix.T)
    np.testing.assert_allclose(
        dbn.get_cpds(("S", 0)).get_values().ravel(), expert.initial_probabilities
    )
    # by default P(S_0) of the export is the cluster prior (positive everywhere)
    default = expert.to_pgmpy().get_cpds(("S", 0)).get_values().ravel()
    np.testing.assert_array_equal(default, expert.cluster_prior)
    assert cpd1.state_names[("S", 1)] == list(range(M))
    assert dbn.check_model()


def test_bif_round_trip_through_pgmpy(tmp_path, expert: ExpertDBN) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.readwrite import BIFReader

    path = tmp_path / "expert.bif"
    interop.save_bif(expert, str(path))
    bn = BIFReader(str(path)).get_model()
    names = {str(n) for n in bn.nodes}
    assert names == {"S_0", "S_1"}
    cpd = bn.get_cpds("S_1")
    np.testing.assert_allclose(cpd.get_values(), expert.transition_matrix.T, atol=1e-6)
    assert not list(tmp_path.glob(".*.tmp"))
    old = tmp_path / "old.bif"
    with pytest.warns(DeprecationWarning, match="save_bif"):
        expert.save_bif(str(old))
    assert old.read_text() == path.read_text()


def test_summary_mentions_every_cluster(expert: ExpertDBN) -> None:
    text = expert.summary()
    assert f"{expert.n_clusters} clusters" in text
    assert len([ln for ln in text.splitlines() if ln.strip()[:1].isdigit()]) >= expert.n_clusters


def test_summary_prints_speeds_with_significant_digits_and_units() -> None:
    """km/s (or degrees/s) speeds read 0.00 with fixed decimals; they must not."""
    means = np.array([[0.0, 0.0, 0.003, 0.0], [1.0, 0.5, 0.0012, 0.0009]])
    model = ExpertDBN.from_parameters(
        means, np.stack([np.eye(4) * 1e-4] * 2), np.array([[0.9, 0.1], [0.2, 0.8]]), dt=60.0
    )
    text = model.summary()
    assert "0.003" in text and "0.0015" in text  # the speeds, |(0.0012, 0.0009)| = 0.0015
    assert "velocities and speeds in units/s" in text


def test_fit_expert_same_seed_same_model() -> None:
    demos = dbnoil.simulate_demonstrations(25, seed=4)
    a, b = fit_expert(demos, seed=4), fit_expert(demos, seed=4)
    assert a.equals(b)
    c = fit_expert(demos, seed=5)
    assert not a.equals(c)


# ------------------------------------------------------------------ from_parameters validation
def _good_parameters() -> dict:
    return {
        "means": np.array([[0.0, 0, 1, 0], [5, 0, 0, 1]]),
        "covariances": np.stack([np.eye(4)] * 2),
        "transition_matrix": [[0.9, 0.1], [0.2, 0.8]],
    }


@pytest.mark.parametrize(
    ("override", "name"),
    [
        ({"means": [[0.0, 0, 1, 0], [5.0, 0]]}, "means"),  # ragged
        ({"means": np.zeros((2, 3))}, "means"),  # odd D
        ({"means": np.zeros((0, 4))}, "means"),
        ({"means": np.zeros(4)}, "means"),
        ({"means": np.zeros((2, 4)) + 1j}, "means"),
        ({"means": "abc"}, "means"),
        ({"covariances": [np.eye(4), np.eye(3)]}, "covariances"),  # ragged
        ({"covariances": np.stack([np.eye(4)] * 3)}, "covariances"),
        ({"covariances": np.stack([np.eye(3)] * 2)}, "covariances"),
        ({"covariances": None}, "covariances"),
        ({"transition_matrix": [[0.9, 0.1], [0.2]]}, "transition_matrix"),
        ({"transition_matrix": np.eye(3)}, "transition_matrix"),
        ({"transition_matrix": "ab"}, "transition_matrix"),
        ({"initial_probabilities": [0.5, 0.25, 0.25]}, "initial_probabilities"),
        ({"initial_probabilities": [[0.5], [0.5]]}, "initial_probabilities"),
        ({"A": np.eye(3)}, "A"),
        ({"A": [[1, 0], [0]]}, "A"),
        ({"B": np.eye(3)}, "B"),
        ({"B": np.eye(4)}, "inputs"),  # k = 4 but the default inputs have 2 columns
        ({"B": np.eye(4), "inputs": np.zeros((2, 3))}, "inputs"),
        ({"process_noise": "x"}, "process_noise"),
        ({"process_noise": [[1.0, 2.0], [3.0]]}, "process_noise"),  # ragged
        ({"R": [[1.0, 2.0], [3.0]]}, "R"),
        ({"process_noise": -1.0}, "process_noise"),
        ({"process_noise": np.stack([np.eye(4)] * 3)}, "process_noise"),
        ({"H": np.eye(2)}, "H"),
        ({"R": -0.5}, "R"),
        ({"R": float("nan")}, "R"),
        ({"R": np.eye(3)}, "R"),
        ({"R": "0.1"}, "R"),
        ({"cluster_prior": [1.0]}, "cluster_prior"),
        ({"cluster_prior": [0.5, "a"]}, "cluster_prior"),
        ({"dt": "0.5"}, "dt"),
        ({"dt": True}, "dt"),
        ({"dt": 0.0}, "dt"),
        ({"metadata": "abc"}, "metadata"),
    ],
    ids=repr,
)
def test_from_parameters_names_the_bad_parameter(override, name) -> None:
    with pytest.raises(ModelError, match=name):
        ExpertDBN.from_parameters(**{**_good_parameters(), **override})


def test_from_parameters_accepts_good_parameters() -> None:
    model = ExpertDBN.from_parameters(
        **_good_parameters(),
        initial_probabilities=np.array([1, 0]),  # integer arrays are numbers too
        process_noise=np.float64(0.2),
        R=np.array(0.01),
        cluster_prior=[0.25, 0.75],
    )
    np.testing.assert_allclose(model.dynamics.noise, 0.2 * np.stack([np.eye(4)] * 2))
    np.testing.assert_allclose(model.observation.R, 0.01 * np.eye(2))
    np.testing.assert_allclose(model.cluster_prior, [0.25, 0.75])


def test_constructor_rejects_a_non_finite_prior_and_bad_extras() -> None:
    with pytest.raises(ModelError, match="cluster prior"):
        ExpertDBN(**two_cluster_cpds(), dt=0.5, cluster_prior=[np.nan, np.nan])
    with pytest.raises(ModelError, match="training"):
        ExpertDBN(**two_cluster_cpds(), dt=0.5, training={"counts": [1, 2]})
    with pytest.raises(ModelError, match="metadata"):
        ExpertDBN(**two_cluster_cpds(), dt=0.5, metadata=[("a", 1)])
    with pytest.raises(ModelError, match="cluster prior"):
        ExpertDBN(**two_cluster_cpds(), dt=0.5, cluster_prior="ab")


def test_fitted_expert_initial_choices(expert: ExpertDBN) -> None:
    """P(S_0) of a fitted expert holds only the demonstrations' first clusters."""
    p0 = initial_distribution("start", expert.params)
    prior = initial_distribution("prior", expert.params)
    assert (p0 == 0).sum() > (prior == 0).sum()
    with pytest.warns(DeprecationWarning, match="initial='start'"):
        np.testing.assert_array_equal(initial_distribution("model", expert.params), p0)
    pi = initial_distribution("stationary", expert.params)
    np.testing.assert_allclose(pi @ expert.transition_matrix, pi, atol=1e-12)


@pytest.mark.parametrize(
    "bad",
    [[[0.5, 0.5], [0.5]], [[True, False], [False, True]], [[0.5 + 1j, 0.5], [0.5, 0.5]],
     [["0.5", "0.5"], ["0.5", "0.5"]], [[None, 1.0], [0.0, 1.0]]],
)
def test_cpds_refuse_arrays_that_are_not_real_numbers(bad) -> None:
    with pytest.raises(ModelError, match="transition matrix"):
        TransitionCPD(bad)


def _evidence_answers(dbn, M: int, k: int = 2) -> np.ndarray:
    """pgmpy's exact forward inference of ``("S", k)`` from evidence ``("S", 0) = s``, per s."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.inference import DBNInference

        infer = DBNInference(dbn)
        return np.array(
            [infer.forward_inference([("S", k)], {("S", 0): s})[("S", k)].values for s in range(M)]
        )


@pytest.mark.parametrize("which", ["fitted", "by hand, P(S_0) and the prior with zeros"])
def test_the_default_pgmpy_export_answers_evidence_from_every_cluster(which, expert) -> None:
    """The default export (no initial=) answers pgmpy's evidence queries from *every*
    cluster with finite values, equal to next_cluster_distribution; an export of P(S_0)
    answers NaN for the clusters no demonstration started in (what the default did)."""
    if which == "fitted":
        model = expert
    else:
        model = ExpertDBN.from_parameters(
            np.array([[0.0, 0, 1, 0], [5.0, 0, 0, 1], [9.0, 0, 0, 0]]),
            np.stack([np.eye(4)] * 3),
            [[0.8, 0.2, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]],
            initial_probabilities=[1.0, 0.0, 0.0],
            cluster_prior=[0.5, 0.5, 0.0],
        )
    M = model.n_clusters
    assert (model.initial_probabilities == 0).any()
    got = _evidence_answers(model.to_pgmpy(), M)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, model.next_cluster_distribution(np.arange(M), 2), atol=1e-10)
    start = _evidence_answers(model.to_pgmpy(initial="start"), M)
    assert np.isnan(start[model.initial_probabilities == 0]).all()


def test_pgmpy_export_answers_evidence_queries_from_every_cluster(expert: ExpertDBN) -> None:
    """With initial="prior" no cluster has P(S_0) = 0: pgmpy's exact DBNInference from any
    cluster is finite and equals next_cluster_distribution."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pgmpy.inference import DBNInference

        assert (expert.initial_probabilities == 0).any()  # why initial="start" gives NaN
        dbn = expert.to_pgmpy(initial="prior")
        np.testing.assert_allclose(
            dbn.get_cpds(("S", 0)).get_values().ravel(), expert.cluster_prior
        )
        infer = DBNInference(dbn)
        M = expert.n_clusters
        for s in range(M):
            got = infer.forward_inference([("S", 2)], {("S", 0): s})[("S", 2)].values
            assert np.all(np.isfinite(got))
            np.testing.assert_allclose(got, expert.next_cluster_distribution(s, 2), atol=1e-10)
    assert dbn.name == f"dbnoil_expert_{M}_clusters"
    stationary = expert.to_pgmpy(initial="stationary").get_cpds(("S", 0)).get_values().ravel()
    np.testing.assert_allclose(stationary, initial_distribution("stationary", expert.params))
    labelled = expert.to_pgmpy(state_names="label", name="my expert")
    assert labelled.name == "my expert"
    assert labelled.get_cpds(("S", 1)).state_names[("S", 0)][:2] == ["s0", "s1"]
    with pytest.raises(dbnoil.ConfigError):
        expert.to_pgmpy(state_names="names")
    with pytest.raises(dbnoil.ConfigError):
        expert.to_pgmpy(initial="posterior")


def test_pgmpy_simulate_runs_on_the_export(expert: ExpertDBN) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dbn = expert.to_pgmpy(initial="prior")
        samples = dbn.simulate(n_samples=3000, n_time_slices=3, seed=0)
    S0 = samples[("S", 0)].to_numpy().astype(int)
    S1 = samples[("S", 1)].to_numpy().astype(int)
    assert samples.shape == (3000, 3) and S0.min() >= 0 and S0.max() < expert.n_clusters
    # the sampled chain follows the exported CPDs: P(S_0) and the first-step marginal
    M = expert.n_clusters
    freq0 = np.bincount(S0, minlength=M) / len(S0)
    freq1 = np.bincount(S1, minlength=M) / len(S1)
    np.testing.assert_allclose(freq0, expert.cluster_prior, atol=0.03)
    np.testing.assert_allclose(freq1, expert.cluster_prior @ expert.transition_matrix, atol=0.03)
