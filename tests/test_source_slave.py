"""The source FMUs' slaves in-process: the fast step and fast readers agree with ``self.values``."""

from __future__ import annotations

import numpy as np
import pytest

from fmus.aero_load import AeroLoad
from fmus.rail_excitation import RailExcitation

H = 1e-3


def _started(cls, **parameters):
    slave = cls(instance_name="s")
    slave.setup_experiment(0.0, 1.0)
    slave.enter_initialization_mode()
    for name, value in parameters.items():
        slave.vars[_vr(slave, name)].setter(value)
    slave.exit_initialization_mode()
    return slave


def _vr(slave, name: str) -> int:
    return next(vr for vr, v in slave.vars.items() if v.name == name)


@pytest.mark.parametrize("cls", [AeroLoad, RailExcitation])
def test_fast_steps_publish_what_values_and_the_readers_show(cls) -> None:
    slave = _started(cls)
    names = list(cls.OUTPUT_NAMES)
    outputs = slave.real_reader([_vr(slave, n) for n in names])
    mixed = slave.real_reader([_vr(slave, names[-1]), _vr(slave, "sigma" if cls is RailExcitation else "rho"),
                               _vr(slave, names[0])])
    for n in range(30):
        slave.do_step(n * H, H)
        fast = outputs()
        t = (n + 1) * H
        point = slave._point(t)  # the model evaluated at this one time
        assert list(fast) == point
        assert [slave.values[name] for name in names] == point
        assert mixed() == (point[-1], slave.values["sigma" if cls is RailExcitation else "rho"], point[0])
        # pythonfmu's generic getter sees the same
        assert slave.get_real([_vr(slave, names[0])]) == [point[0]]


def test_initialization_mode_reads_follow_the_parameters() -> None:
    slave = AeroLoad(instance_name="s")
    slave.setup_experiment(5.0, 6.0)  # the car moves at t = 5 s: F_hx = 1/2 C_hx rho v^2 A != 0
    slave.enter_initialization_mode()
    read = slave.real_reader([_vr(slave, "F_hx")])
    slave.vars[_vr(slave, "rho")].setter(1.0)
    first = read()[0]
    slave.vars[_vr(slave, "rho")].setter(2.0)
    assert first != 0.0 and read()[0] == pytest.approx(2.0 * first, rel=1e-15)
    slave.exit_initialization_mode()
    assert read()[0] == pytest.approx(2.0 * first, rel=1e-15)


def test_state_restore_shows_the_restored_outputs() -> None:
    slave = _started(RailExcitation)
    read = slave.real_reader([_vr(slave, n) for n in RailExcitation.OUTPUT_NAMES])
    for n in range(5):
        slave.do_step(n * H, H)
    saved, at_save = slave._get_fmu_state(), read()
    for n in range(5, 9):
        slave.do_step(n * H, H)
    assert read() != at_save
    slave._set_fmu_state(saved)
    assert read() == at_save
    assert tuple(slave.values[n] for n in RailExcitation.OUTPUT_NAMES) == at_save
    slave.do_step(5 * H, H)  # resumes on the grid
    assert list(read()) == slave._point(6 * H)
    assert np.isfinite(read()).all()
