"""A plant block over a device's joints: actuators coupled through a constant inertia matrix.

The smallest coupled plant (the example of ``docs/design.md``, "Devices as a
roster"): J joints whose accelerations are coupled by a constant, symmetric,
positive-definite inertia matrix ``M`` (a stage whose axes share moving mass, or a
two-link arm linearised about a pose), each joint driven by its actuator's force
``K i`` and damped by its viscous friction::

    M x'' = K i - B x'        (K, B diagonal)

integrated like every motor of the package, semi-implicit (symplectic) Euler on the
physics sub-step with the currents held over the sample::

    v[j+1] = v[j] + dt M^-1 (K i - B v[j]),    x[j+1] = x[j] + dt v[j+1]

``M^-1`` is computed once, when packing (a division per sub-step is the costliest
operation of the loop). With ``M`` diagonal the joints are independent axes, each the
frictionless motor of :func:`~bilateral.plants.motor.motor_substep`.

A plant block is what :func:`bilateral.sim.phases.physics_phase` accepts as a
device's load: an object with ``substep(rows)`` returning the inlined sub-step of the
whole device. This module reads the device's rows by duck typing (``rows.joints[j]``
with ``.x``, ``.v``, ``.dev_s.i_prev``), so it imports nothing above ``plants/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..layout import Declaration, declare


def coupled_inertia_rows(joints: int) -> Declaration:
    """The parameter rows of the block for ``joints`` joints: ``M^-1`` row-major, ``K``, ``B``."""
    return declare("coupled inertia", ("inv_inertia", joints * joints), ("force_constant", joints),
                   ("viscous", joints))


def coupled_inertia_state(joints: int) -> Declaration:
    """The block's scratch state rows: each joint's acceleration within a sub-step."""
    return declare("coupled inertia state", ("acceleration", joints))


@dataclass(frozen=True)
class CoupledInertiaParams:
    """Parameters of the coupled plant (SI units; a linear device: kg, N/A, N s/m).

    Attributes
    ----------
    inertia_kg : tuple of tuple of float
        ``M``, J x J, symmetric and positive definite (kg; kg m^2 for rotary joints).
    force_constant_n_per_a : tuple of float
        Each joint's actuator constant ``K_j`` (N/A), > 0.
    viscous_n_s_per_m : tuple of float
        Each joint's viscous friction ``B_j`` (N s/m), >= 0.
    """

    inertia_kg: tuple[tuple[float, ...], ...]
    force_constant_n_per_a: tuple[float, ...]
    viscous_n_s_per_m: tuple[float, ...]

    def __post_init__(self):
        m = np.asarray(self.inertia_kg, dtype=float)
        n = m.shape[0] if m.ndim == 2 else 0
        if m.ndim != 2 or m.shape != (n, n) or not 1 <= n <= 16:
            raise ConfigError("plant.inertia_kg", f"shape {m.shape}", "a square J x J matrix, 1 <= J <= 16")
        if not np.all(np.isfinite(m)) or not np.array_equal(m, m.T):
            raise ConfigError("plant.inertia_kg", "not finite and symmetric", "M = M^T, finite")
        if np.linalg.eigvalsh(m).min() <= 0.0:
            raise ConfigError("plant.inertia_kg", f"smallest eigenvalue {np.linalg.eigvalsh(m).min():g} kg",
                              "positive definite (every eigenvalue > 0)")
        for key, values, lo_open in (("force_constant_n_per_a", self.force_constant_n_per_a, True),
                                     ("viscous_n_s_per_m", self.viscous_n_s_per_m, False)):
            if len(values) != n:
                raise ConfigError(f"plant.{key}", f"{len(values)} values for {n} joints", f"{n} values")
            for v in values:
                if not math.isfinite(v) or v < 0.0 or (lo_open and v == 0.0):
                    raise ConfigError(f"plant.{key}", f"{v!r} is out of range",
                                      "(0, inf)" if lo_open else "[0, inf)")

    @property
    def joints(self) -> int:
        return len(self.force_constant_n_per_a)

    def pack(self) -> np.ndarray:
        """The block's rows (:func:`coupled_inertia_rows`): ``M^-1`` row-major, then ``K``, ``B``."""
        inv = np.linalg.inv(np.asarray(self.inertia_kg, dtype=float))
        return np.concatenate([inv.ravel(), self.force_constant_n_per_a, self.viscous_n_s_per_m])


@dataclass(frozen=True)
class CoupledInertia:
    """The coupled plant placed in a world: where its rows are, for :func:`substep`.

    Attributes
    ----------
    params_p0 : int
        First row of its parameter band in ``P`` (:func:`coupled_inertia_rows`).
    acc_s0 : int
        First row of its scratch band in ``S`` (:func:`coupled_inertia_state`).
    """

    params_p0: int
    acc_s0: int

    def substep(self, rows):
        """The inlined sub-step ``sub(p, s, i, j, dt)`` of the device whose rows are ``rows``."""
        n = len(rows.joints)
        x_rows = tuple(jr.x for jr in rows.joints)
        v_rows = tuple(jr.v for jr in rows.joints)
        i_rows = tuple(jr.dev_s.i_prev for jr in rows.joints)
        inv0, k0, b0, a0 = self.params_p0, self.params_p0 + n * n, self.params_p0 + n * n + n, self.acc_s0

        @njit(inline="always")
        def sub(p, s, i, j, dt):
            # accelerations from the old velocities first (M^-1 mixes every joint's force)
            for r in range(n):
                acc = 0.0
                for c in range(n):
                    force = p[k0 + c, i] * s[i_rows[c], i] - p[b0 + c, i] * s[v_rows[c], i]
                    acc += p[inv0 + r * n + c, i] * force
                s[a0 + r, i] = acc
            for r in range(n):
                v_new = s[v_rows[r], i] + s[a0 + r, i] * dt
                s[v_rows[r], i] = v_new
                s[x_rows[r], i] = s[x_rows[r], i] + v_new * dt

        return sub
