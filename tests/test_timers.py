"""MuJoCo's profiler timers off while the engine steps (ftc/model/timers.py): MuJoCo's own
timer fields say whether the clock was read, and the physics is MuJoCo's own step."""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from ftc.model.plant import PlantSettings, load_model
from ftc.model.timers import timers_off

STEP = int(mujoco.mjtTimer.mjTIMER_STEP)


def _plant() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = load_model(None, PlantSettings("RK4", 1e-3))  # the paper's plant (123)
    d = mujoco.MjData(m)
    d.ctrl[0] = 0.3
    return m, d


def _steps(m: mujoco.MjModel, d: mujoco.MjData, n: int) -> np.ndarray:
    for _ in range(n):
        mujoco.mj_step(m, d)
    return np.concatenate([[d.time], d.qpos, d.qvel])


def test_no_clock_is_read_inside_and_the_clock_is_back_after() -> None:
    m, d = _plant()
    with timers_off():
        _steps(m, d, 50)
    # MuJoCo counts the steps always, and adds their durations only through mjcb_time
    assert d.timer[STEP].number == 50
    assert d.timer[STEP].duration == 0.0
    _steps(m, d, 50)
    assert d.timer[STEP].number == 100
    assert d.timer[STEP].duration > 0.0


def test_the_physics_is_the_same_bit_for_bit() -> None:
    m, d_on = _plant()
    _, d_off = _plant()
    on = _steps(m, d_on, 300)
    with timers_off():
        off = _steps(m, d_off, 300)
    assert np.array_equal(on, off)
    assert abs(on[1]) > 1e-3  # the rotor moved


def test_nested_and_concurrent_blocks_restore_the_clock_once_all_are_closed() -> None:
    m, d = _plant()
    inner_open = threading.Event()
    release = threading.Event()

    def other() -> None:
        with timers_off():
            inner_open.set()
            release.wait(10)

    with timers_off():
        t = threading.Thread(target=other)
        t.start()
        inner_open.wait(10)
    # the main block closed, the thread's is still open: no clock yet
    _steps(m, d, 5)
    assert d.timer[STEP].duration == 0.0
    release.set()
    t.join(10)
    _steps(m, d, 5)
    assert d.timer[STEP].duration > 0.0
