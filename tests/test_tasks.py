"""The task objects of Section VI: targets, weights, energies, validation, tails, stage costs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from shipped import TASK_IDS

from parkour_gym import tasks
from parkour_gym.errors import ImpactError
from parkour_gym.rollout import rollout
from parkour_gym.symbolic import SymbolicSystem
from parkour_gym.systems.parkourbot import SPEC
from parkour_gym.tasks import make_task, task_entry

#: The ParkourBot's registered tasks (the paper's three cases).
PARKOURBOT_TASKS = tuple(t for t in TASK_IDS if task_entry(t).spec is SPEC)

X0 = np.array([-1.0, -0.5, 1.0, 1.0])
RIGHT, LEFT = math.pi / 4, 3 * math.pi / 4

start_states = st.tuples(
    st.floats(-1.0, 1.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0).filter(lambda v: v != 0),
    st.floats(-2.0, 2.0),
).map(np.array)


@given(x0=start_states, n=st.integers(1, 12))
def test_bounce_targets_alternate_mirrored_and_start(x0, n):
    task = make_task("bounce", n_impacts=n, x0=x0)
    mirrored = np.array([-x0[0], x0[1], -x0[2], x0[3]])
    assert task.targets.shape == (n, 4) and task.n_impacts == n
    for k in range(1, n + 1):
        np.testing.assert_array_equal(task.targets[k - 1], mirrored if k % 2 == 1 else x0)
        np.testing.assert_array_equal(task.weights[k - 1], np.eye(4))
    assert task.system.scheduled_value("E", 1) == 0.0
    np.testing.assert_array_equal(task.x0, x0)


@given(x0=start_states, n=st.integers(1, 12))
def test_initial_guess_alternates_starting_with_the_wall_ahead(x0, n):
    task = make_task("bounce", n_impacts=n, x0=x0)
    first, second = (math.pi / 5, 4 * math.pi / 5) if x0[2] > 0 else (4 * math.pi / 5, math.pi / 5)
    expected = [first if k % 2 == 0 else second for k in range(n)]
    np.testing.assert_allclose(task.initial_guess[:, 0], expected, rtol=0, atol=1e-15)
    assert task.initial_guess.shape == (n, 1)


@pytest.mark.parametrize("n", [1, 6, 9])
def test_bounce_terminal_weights_only_the_last_impact(n):
    task = make_task("bounce-terminal", n_impacts=n)
    assert (task.weights[:-1] == 0).all()
    np.testing.assert_array_equal(task.weights[-1], np.eye(4))
    np.testing.assert_array_equal(task.targets, make_task("bounce", n_impacts=n).targets)
    # The cost is the last stage alone.
    angles = [RIGHT + 0.01 if k % 2 == 0 else LEFT - 0.01 for k in range(n)]
    traj = task.rollout(angles)
    e = traj.x_plus[-1] - task.targets[-1]
    assert task.cost(angles) == pytest.approx(0.5 * e @ e, rel=1e-14)


@given(h=st.floats(0.0, 0.3), m=st.floats(0.5, 2.0), g=st.floats(0.5, 2.0),
       n=st.integers(1, 10))
def test_climb_heights_and_energy(h, m, g, n):
    task = make_task("climb", n_impacts=n, h=h, m=m, g=g)
    q2_0 = X0[1]
    np.testing.assert_allclose(task.targets[:, 1], q2_0 + h * np.arange(n), rtol=0, atol=1e-15)
    for k in range(1, n + 1):
        assert task.system.scheduled_value("E", k) == pytest.approx(m * g * h, rel=1e-15)
        np.testing.assert_array_equal(task.weights[k - 1], np.diag([0.0, 1.0, 0.0, 0.0]))
    assert task.system.params.m == m and task.system.params.g == g


def test_climb_cost_weights_only_the_height():
    task = make_task("climb", n_impacts=3)
    angles = [0.7, 2.5, 0.6]
    traj = task.rollout(angles)
    heights = -0.5 + 0.15 * np.arange(3)
    assert task.cost(angles) == pytest.approx(0.5 * np.sum((traj.x_plus[:, 1] - heights) ** 2))


def test_climb_target_heights_and_energy_list():
    task = make_task("climb", n_impacts=3, targets=[0.0, 0.1, 0.2], energy=[0.1, 0.0, 0.2])
    np.testing.assert_array_equal(task.targets[:, 1], [0.0, 0.1, 0.2])
    assert [task.system.scheduled_value("E", k) for k in (1, 2, 3)] == [0.1, 0.0, 0.2]
    # The tail of the task keeps the energies of its impacts.
    tail = task.with_start(X0, first_impact=2)
    assert [tail.system.scheduled_value("E", k) for k in (1, 2)] == [0.0, 0.2]


def test_custom_weights_and_time_cost():
    task = make_task("bounce", n_impacts=2, Q=[1.0, 2.0, 3.0, 4.0], time_weight=0.5,
                     time_targets=[1.0, 3.0])
    np.testing.assert_array_equal(task.weights[1], np.diag([1.0, 2.0, 3.0, 4.0]))
    x = np.array([0.1, 0.2, 0.3, 0.4])
    e = x - task.targets[0]
    assert task.stage_cost(1, x, 1.5) == pytest.approx(
        0.5 * (e[0] ** 2 + 2 * e[1] ** 2 + 3 * e[2] ** 2 + 4 * e[3] ** 2) + 0.5 * 0.5 * 0.25
    )
    dx, dtau = task.stage_cost_gradient(1, x, 1.5)
    np.testing.assert_allclose(dx, [1.0 * e[0], 2 * e[1], 3 * e[2], 4 * e[3]])
    assert dtau == pytest.approx(0.25)
    # The batched form: every impact at once, rows equal to the single-impact calls.
    X, taus = np.array([x, 2 * x]), np.array([1.5, 2.5])
    DX, DT = task.stage_cost_gradient(np.array([1, 2]), X, taus)
    for row, k in enumerate((1, 2)):
        dx_k, dtau_k = task.stage_cost_gradient(k, X[row], taus[row])
        np.testing.assert_allclose(DX[row], dx_k, rtol=1e-15)
        assert DT[row] == pytest.approx(dtau_k, rel=1e-15)
    e2 = 2 * x - task.targets[1]
    np.testing.assert_allclose(DX[1], [1.0 * e2[0], 2 * e2[1], 3 * e2[2], 4 * e2[3]])
    assert DT[1] == pytest.approx(0.5 * (2.5 - 3.0))
    hxx, hxt, htt = task.stage_cost_hessian(1, x, 1.5)
    np.testing.assert_array_equal(hxx, np.diag([1.0, 2.0, 3.0, 4.0]))
    assert (hxt == 0).all() and htt == 0.5


def test_energy_as_control_guess_and_system():
    task = make_task("climb", n_impacts=4, energy_as_control=True)
    assert task.initial_guess.shape == (4, 2)
    np.testing.assert_allclose(task.initial_guess[:, 1], 0.15)
    assert task.system.controls == ("theta", "E") and task.system.control_dim == 2
    assert task.system.schedule == {}
    assert task.options["energy_as_control"] is True


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        (dict(name="jump"), "jump"),
        (dict(n_impacts=0), "n_impacts"),
        (dict(n_impacts=2.5), "n_impacts"),
        (dict(x0=[1.0, 2.0, 3.0]), "x0"),
        (dict(x0=[0.0, 0.0, float("nan"), 1.0]), "x0"),
        (dict(h=float("nan")), "h"),
        (dict(Q=np.ones((3, 3))), "Q"),
        (dict(Q=[[1.0, 2.0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]), "Q"),
        (dict(Q=[1.0, -1.0, 1.0, 1.0]), "Q"),
        (dict(Q=[1.0, float("nan"), 1.0, 1.0]), "Q"),
        (dict(targets=np.zeros((5, 4))), "targets"),
        (dict(energy=[0.0, 0.1]), "energy"),
        (dict(energy=float("nan")), "energy"),
        (dict(initial_guess=[0.7, 2.4]), "initial_guess"),
        (dict(initial_guess=[0.7] * 5 + [float("nan")]), "initial_guess"),
        (dict(time_weight=-1.0), "time_weight"),
        (dict(time_weight=float("nan")), "time_weight"),
        (dict(time_targets=[1.0, 2.0]), "time_targets"),
        (dict(time_targets=[float("nan")] * 6), "time_targets"),
        (dict(m=-1.0), "'m'"),
        (dict(l=0.0), "'l'"),
        (dict(params={"g": 2.0}), "params"),  # the parameters are keywords of their own
        (dict(mass=2.0), "mass"),
    ],
)
def test_make_task_errors_name_the_argument(kwargs, word):
    kwargs = {"name": "bounce", **kwargs}
    with pytest.raises(ValueError, match=word):
        make_task(**kwargs)


def test_make_task_targets_validated_for_climb_heights():
    with pytest.raises(ValueError, match="targets"):
        make_task("climb", n_impacts=3, targets=[0.0, 0.1])


@given(first=st.integers(1, 6), data=st.data(), time_weight=st.sampled_from([0.0, 0.4]))
def test_with_start_gives_the_tail_of_the_objective(first, data, time_weight):
    name = data.draw(st.sampled_from(PARKOURBOT_TASKS))
    energy = [0.0, 0.1, 0.05, 0.2, 0.0, 0.1] if name == "climb" else None
    task = make_task(name, n_impacts=6, energy=energy, time_weight=time_weight)
    offsets = data.draw(st.lists(st.floats(-0.1, 0.1), min_size=6, max_size=6))
    angles = np.array([(RIGHT if k % 2 == 0 else LEFT) + u for k, u in enumerate(offsets)])
    try:
        traj = task.rollout(angles)
    except ImpactError:
        assume(False)
    stages = [task.stage_cost(k, traj.x_plus[k - 1], traj.taus[k - 1]) for k in range(1, 7)]
    start, tau_start = traj.start_of(first)
    tail = task.with_start(start, first_impact=first, tau0=tau_start)
    assert tail.n_impacts == 7 - first
    assert tail.cost(angles[first - 1 :]) == pytest.approx(sum(stages[first - 1 :]), rel=1e-9,
                                                           abs=1e-15)
    # A window of two impacts.
    if first <= 5:
        window = task.with_start(start, n_impacts=2, first_impact=first, tau0=tau_start)
        assert window.cost(angles[first - 1 : first + 1]) == pytest.approx(
            sum(stages[first - 1 : first + 1]), rel=1e-9, abs=1e-15
        )


def test_with_start_rejects_impacts_outside_the_task():
    task = make_task("bounce", n_impacts=4)
    for kwargs in (dict(first_impact=5), dict(first_impact=0), dict(first_impact=3, n_impacts=3)):
        with pytest.raises(ValueError, match="outside"):
            task.with_start(X0, **kwargs)


@given(
    data=st.data(),
    name=st.sampled_from(PARKOURBOT_TASKS),
    n=st.integers(1, 8),
    time_weight=st.floats(0.0, 2.0),
)
def test_stage_cost_batch_equals_stage_cost(data, name, n, time_weight):
    task = make_task(name, n_impacts=n, time_weight=time_weight)
    b = data.draw(st.integers(1, 10))
    k = np.array(data.draw(st.lists(st.integers(1, n), min_size=b, max_size=b)))
    x = np.array(data.draw(st.lists(st.lists(st.floats(-5, 5), min_size=4, max_size=4),
                                    min_size=b, max_size=b)))
    tau = np.array(data.draw(st.lists(st.floats(0, 30), min_size=b, max_size=b)))
    batch = task.stage_cost_batch(k, x, tau)
    assert batch.shape == (b,)
    for i in range(b):
        e = x[i] - task.targets[k[i] - 1]
        reference = 0.5 * e @ task.weights[k[i] - 1] @ e + 0.5 * time_weight * (
            tau[i] - 2.0 * k[i]
        ) ** 2
        assert task.stage_cost(int(k[i]), x[i], tau[i]) == pytest.approx(reference, rel=1e-12,
                                                                          abs=1e-12)
        assert batch[i] == pytest.approx(task.stage_cost(int(k[i]), x[i], tau[i]), rel=1e-12,
                                         abs=1e-12)


def test_trajectory_cost_is_the_sum_of_stage_costs():
    task = make_task("bounce", n_impacts=4)
    angles = [0.8, 2.3, 0.75, 2.4]
    traj = rollout(task.system, task.x0, angles)
    expected = sum(0.5 * np.sum((traj.x_plus[k] - task.targets[k]) ** 2) for k in range(4))
    assert task.trajectory_cost(traj) == pytest.approx(expected, rel=1e-14)
    assert task.cost(angles) == pytest.approx(expected, rel=1e-14)
    with pytest.raises(ValueError, match="4 impacts"):
        task.cost(angles[:3])


def test_task_ids_and_system():
    assert PARKOURBOT_TASKS == ("bounce-terminal", "bounce", "climb")
    # The module's constants are read from the registry: every system's tasks are there.
    assert tasks.TASK_IDS == tasks.task_ids()
    assert tasks.task_ids()[:len(TASK_IDS)] == TASK_IDS  # the built-in ones first
    assert set(tasks.SUCCESS_THRESHOLDS) == set(tasks.task_ids())
    for name in PARKOURBOT_TASKS:
        task = make_task(name)
        assert task.name == name and task.n_impacts == 6
        assert type(task.system) is SymbolicSystem and task.system.spec is SPEC
        np.testing.assert_array_equal(task.x0, X0)
        entry = task_entry(name)
        assert entry.entry_point == "parkour_gym.envs.parkour:ParkourBotEnv"
        assert task.success_threshold == entry.success_threshold == tasks.SUCCESS_THRESHOLDS[name]
        assert task.options["n_impacts"] == 6 and task.options["m"] == 1.0
    with pytest.raises(ValueError, match="unknown task 'jump'"):
        task_entry("jump")


@pytest.mark.parametrize("name", TASK_IDS)
@given(seed=st.integers(0, 2**32 - 1), time_weight=st.sampled_from([0.0, 0.3]))
def test_trajectory_cost_is_the_stage_costs_added_in_order(name, seed, time_weight):
    """J of a rollout (batched stage costs) equals the environments' per-step stage costs added
    in impact order, bit for bit, with and without an impact-time cost."""
    kwargs = {"time_weight": time_weight} if time_weight else {}
    try:
        task = make_task(name, **kwargs)
    except (TypeError, ValueError):
        task = make_task(name)
    guess = task.initial_guess
    rng = np.random.default_rng(seed)
    try:
        trajectory = task.rollout(guess + rng.normal(0.0, 0.01, size=guess.shape))
    except ImpactError:
        assume(False)
    total = 0.0
    for k in range(1, trajectory.n_impacts + 1):
        total += task.stage_cost(k, trajectory.x_plus[k - 1], trajectory.taus[k - 1])
    assert task.trajectory_cost(trajectory) == total


@given(first=st.integers(1, 6), data=st.data())
def test_a_tails_weight_pairs_and_compiled_cost_are_its_own(first, data):
    """A tail shares its parent's weight pairs only where every ``Q_k`` has the same nonzero
    entries; either way they are the tail's own, and its compiled cost is ``tail.cost``."""
    import dataclasses

    from planners.compiled import compiled_cost

    task = make_task("climb", n_impacts=6, energy=[0.0, 0.1, 0.05, 0.2, 0.0, 0.1])
    uniform = data.draw(st.booleans())
    diagonals = data.draw(st.lists(st.lists(st.sampled_from([0.0, 1.0, 2.5]), min_size=4,
                                            max_size=4), min_size=1 if uniform else 6, max_size=6))
    diagonals = diagonals * 6 if uniform else diagonals
    task = dataclasses.replace(task, weights=np.array([np.diag(d) for d in diagonals[:6]]))
    tail = task.with_start(task.x0, first_impact=first)
    own = np.argwhere((tail.weights != 0).any(axis=0)).reshape(-1, 2)
    np.testing.assert_array_equal(tail.weight_pairs, own)
    controls = task.guess_from(task.x0)[first - 1:]
    try:
        expected = tail.cost(controls)
    except ImpactError:
        assume(False)
    value = compiled_cost(tail, controls.ravel())
    assert value is None or value == expected
