"""ctypes views of the dynamics' C structs (fmus/native/ec_matrices.h ...) for the native tests."""

from __future__ import annotations

import ctypes

import numpy as np

from components.model import ModelVariant
from components.params import ElevatorParams
from tests.native_lib import native_library

DOUBLE_P = ctypes.POINTER(ctypes.c_double)
N_DOF, N_ROLLER, N_CAR = 17, 12, 5


class Params(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in ElevatorParams().as_dict()]

    @classmethod
    def of(cls, params: ElevatorParams) -> "Params":
        return cls(**params.as_dict())


class Variant(ctypes.Structure):
    _fields_ = [("excitation_signs", ctypes.c_int), ("matrices", ctypes.c_int)]

    @classmethod
    def of(cls, variant: ModelVariant) -> "Variant":
        return cls(*variant.codes)


class Matrices(ctypes.Structure):
    _fields_ = [("params", Params), ("variant", Variant),
                ("excitation_signs", ctypes.c_double * N_ROLLER), ("facing", ctypes.c_double * N_ROLLER),
                ("G", ctypes.c_double * (N_ROLLER * N_CAR)), ("M", ctypes.c_double * N_DOF),
                ("C", ctypes.c_double * (N_DOF * N_DOF)), ("K_s", ctypes.c_double * (N_DOF * N_DOF))]


def ptr(a: np.ndarray) -> ctypes._Pointer:
    """A float64 C-contiguous array as ``double *`` (the caller keeps the array alive)."""
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(DOUBLE_P)


def view(field, shape) -> np.ndarray:
    """A ctypes array field as a numpy array (a copy)."""
    return np.ctypeslib.as_array(field).reshape(shape).copy()


def matrices_library() -> ctypes.CDLL:
    return native_library(["ec_linalg.c", "ec_matrices.c"])


def c_matrices(lib: ctypes.CDLL, params: ElevatorParams, variant: ModelVariant) -> Matrices:
    m = Matrices()
    lib.ec_matrices_init(ctypes.byref(m), ctypes.byref(Params.of(params)), Variant.of(variant))
    return m


N_STATE, N_XU = 3 * N_DOF, 3 * N_DOF + 17


class Newmark(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in ("dt", "beta", "gamma", "a0", "a1")]


class Transition(ctypes.Structure):
    _fields_ = [("k_ref", ctypes.c_double * N_ROLLER), ("T0", ctypes.c_double * (N_STATE * N_XU)),
                ("Y", ctypes.c_double * (N_STATE * N_ROLLER)), ("h", ctypes.c_double * N_ROLLER),
                ("H_off", ctypes.c_double * (N_ROLLER * N_ROLLER)), ("H_off_norm", ctypes.c_double),
                ("gain", ctypes.c_double * N_ROLLER), ("B_aero", ctypes.c_double * (N_DOF * 5)),
                ("T0d", ctypes.c_double * ((N_STATE + N_ROLLER) * N_XU))]


#: the sources of the dynamics' C port, in dependency order
DYNAMICS_SOURCES = ["ec_repr.c", "ec_linalg.c", "ec_matrices.c", "ec_contact.c", "ec_newmark.c", "ec_transition.c",
                    "ec_statics.c", "ec_nonlinear.c", "ec_dynamics.c"]


def dynamics_library() -> ctypes.CDLL:
    lib = native_library(DYNAMICS_SOURCES)
    lib.ec_dynamics_size.restype = ctypes.c_size_t
    return lib


class NativeDynamics:
    """``ec_dynamics`` through ctypes, with the Python ``ElevatorDynamics`` calls it ports."""

    def __init__(self, lib: ctypes.CDLL, params: ElevatorParams, dt: float, mode: int, beta: float = 0.25,
                 gamma: float = 0.5, variant: ModelVariant = ModelVariant()) -> None:
        self.lib = lib
        self.buf = ctypes.create_string_buffer(lib.ec_dynamics_size())
        self.message = ctypes.create_string_buffer(1024)
        self._check(lib.ec_dynamics_init(self.buf, ctypes.byref(Params.of(params)), ctypes.c_double(dt), mode,
                                         ctypes.c_double(beta), ctypes.c_double(gamma), Variant.of(variant),
                                         self.message, 1024))
        self._out = np.empty(2 * N_CAR + 2 * N_ROLLER)

    def _check(self, code: int) -> None:
        if code != 0:
            raise ValueError(self.message.value.decode())

    def initialize(self, loads: np.ndarray, e: np.ndarray, t0: float = 0.0) -> None:
        loads, e = np.array(loads, dtype=float), np.array(e, dtype=float)
        self._check(self.lib.ec_dynamics_initialize(self.buf, ptr(loads), ptr(e), ctypes.c_double(t0),
                                                    self.message, 1024))

    def advance_inputs(self, u: np.ndarray) -> None:
        u = np.array(u, dtype=float)
        self._check(self.lib.ec_dynamics_advance(self.buf, ptr(u), self.message, 1024))

    def outputs(self) -> np.ndarray:
        self.lib.ec_dynamics_outputs(self.buf, ptr(self._out))
        return self._out.copy()


def paper_inputs(n_steps: int, dt: float = 1e-3) -> np.ndarray:
    """The paper ride's aero loads and rail excitation ``[aero, e]`` (n_steps + 1, 17) on the grid ``n dt``."""
    from components.aero import AERO_NAMES
    from components.monolithic import MonolithicConfig, source_signals
    from components.rail import EXCITATION_NAMES

    t = np.arange(n_steps + 1) * dt
    signals = source_signals(MonolithicConfig(dt=dt), t)
    return np.column_stack([signals[name] for name in AERO_NAMES + EXCITATION_NAMES])


def ride_outputs(dyn, U: np.ndarray) -> np.ndarray:
    """Outputs (N + 1, 34) of ``dyn`` (Python or native) initialized at ``U[0]`` and stepped through ``U[1:]``."""
    dyn.initialize(U[0, :5], U[0, 5:])
    rows = [dyn.outputs()]
    for u in U[1:]:
        dyn.advance_inputs(u)
        rows.append(dyn.outputs())
    return np.array(rows)


def peak_relative(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Largest ``|got - ref|`` of each column relative to its peak ``|ref|`` (columns identically 0: absolute)."""
    peak = np.max(np.abs(ref), axis=0)
    return np.max(np.abs(got - ref), axis=0) / np.where(peak > 0, peak, 1.0)
