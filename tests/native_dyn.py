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
