"""The ElevatorDynamics slave in-process: fast accessors, self.values kept current, state, step paths."""

import numpy as np
import pytest

from components.dynamics import OUTPUT_NAMES, ElevatorDynamics as DynamicsModel
from fmus.elevator_dynamics import INPUT_NAMES, ElevatorDynamics

H = 1e-3
CAR = OUTPUT_NAMES[:10]


def inputs(n: int) -> tuple:
    t = n * H
    return tuple([120.0 * np.sin(7.0 * t), 30.0, 5.0, -4.0, 8.0 * t]
                 + (1e-4 * np.sin(50.0 * t + np.arange(12))).tolist())


def started(mode: int) -> ElevatorDynamics:
    slave = ElevatorDynamics(instance_name="dyn")
    slave.setup_experiment(0.0, 1.0)
    slave.values["stiffness_mode"] = mode
    slave.enter_initialization_mode()
    slave.values.update(zip(INPUT_NAMES, inputs(0)))
    slave.exit_initialization_mode()
    return slave


def vrs(slave: ElevatorDynamics, names) -> list[int]:
    refs = {v.name: v.value_reference for v in slave.vars.values()}
    return [refs[name] for name in names]


def model_run(mode: int, n_steps: int) -> np.ndarray:
    model = DynamicsModel(stiffness_mode=mode)
    u = np.array(inputs(0))
    model.initialize(u[:5], u[5:])
    rows = []
    for n in range(1, n_steps + 1):
        u = np.array(inputs(n))
        model.step(u[:5], u[5:])
        rows.append(model.outputs())
    return np.array(rows)


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_fast_accessors_equal_the_model(mode):
    slave = started(mode)
    write = slave.real_writer(vrs(slave, INPUT_NAMES))
    read_all = slave.real_reader(vrs(slave, OUTPUT_NAMES))
    read_car = slave.real_reader(vrs(slave, CAR))
    rows = []
    for n in range(40):
        write(inputs(n + 1))
        slave.do_step(n * H, H)
        car = read_car()
        rows.append(read_all())
        assert car == rows[-1][:10]
    np.testing.assert_array_equal(np.array(rows), model_run(mode, 40))


def test_values_stay_current_both_ways():
    slave = started(1)
    write = slave.real_writer(vrs(slave, INPUT_NAMES))
    write(inputs(1))
    assert [slave.values[name] for name in INPUT_NAMES] == list(inputs(1))  # fast write -> values
    slave.do_step(0.0, H)
    out = slave.real_reader(vrs(slave, OUTPUT_NAMES))()
    assert tuple(slave.values[name] for name in OUTPUT_NAMES) == out  # model -> values
    # a direct write into values is what the next step uses, also after fast writes
    write(inputs(2))
    slave.values["F_hx"] = 0.0
    slave.do_step(H, H)
    ref = DynamicsModel(stiffness_mode=1)
    u0, u1, u2 = (np.array(inputs(n)) for n in range(3))
    ref.initialize(u0[:5], u0[5:])
    ref.step(u1[:5], u1[5:])
    u2[0] = 0.0
    ref.step(u2[:5], u2[5:])
    assert [slave.values[name] for name in OUTPUT_NAMES] == ref.outputs().tolist()


def test_outputs_do_not_follow_inputs_set_after_the_step():
    slave = started(1)
    write = slave.real_writer(vrs(slave, INPUT_NAMES))
    read = slave.real_reader(vrs(slave, OUTPUT_NAMES))
    write(inputs(1))
    slave.do_step(0.0, H)
    write(inputs(2))  # before reading the outputs of t = h: f_c must stay that of the step
    after = read()
    ref = model_run(1, 1)[0]
    assert after == tuple(ref.tolist())


def test_non_finite_input_fails_the_step_with_its_name():
    slave = started(0)
    write = slave.real_writer(vrs(slave, ["e_3"]))
    write((float("nan"),))
    with pytest.raises(Exception, match="e_3"):
        slave.do_step(0.0, H)


def test_state_round_trip_through_fast_paths():
    slave = started(1)
    write = slave.real_writer(vrs(slave, INPUT_NAMES))
    read = slave.real_reader(vrs(slave, OUTPUT_NAMES))

    def run(n0: int, n1: int) -> list:
        rows = []
        for n in range(n0, n1):
            write(inputs(n + 1))
            slave.do_step(n * H, H)
            rows.append(read())
        return rows

    run(0, 20)
    state = slave._get_fmu_state()
    first = run(20, 40)
    slave._set_fmu_state(state)
    assert run(20, 40) == first


def test_accumulated_time_and_checked_path_agree():
    """A host accumulating t += h steps on the fast path; the checked path gives the same numbers."""
    a, b = started(1), started(1)
    write_a = a.real_writer(vrs(a, INPUT_NAMES))
    t = 0.0
    for n in range(30):
        write_a(inputs(n + 1))
        a.do_step(t, H)
        t += H
        b.values.update(zip(INPUT_NAMES, inputs(n + 1)))
        b._checked_step(n * H, H)
        b._n_comm += 1
        b._publish()
    assert [a.values[k] for k in OUTPUT_NAMES] == [b.values[k] for k in OUTPUT_NAMES]
    with pytest.raises(Exception, match="not on the grid|FMU is at"):
        a.do_step(t + 0.5 * H, H)
