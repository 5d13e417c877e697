"""The payload's rigid-body inertial parameters and their physical consistency.

:class:`InertialParameters` holds mass, centre of mass and inertia about the CoM at the flange,
and converts to and from pinocchio's 10 dynamic parameters
``φ = [m, m·cx, m·cy, m·cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` (``Inertia.toDynamicParameters``
order; inertia about the *flange origin*, flange axes). Its consistency check (m > 0, a
positive-definite inertia, the triangle inequalities, the pseudo-inertia's smallest eigenvalue)
is the one the solve enforces by construction (Rucker & Wensing 2022). Also the package's
shared names: :data:`PHI_NAMES`, :data:`PARAMETER_NAMES` / ``PARAMETER_UNITS`` (what is
reported), ``DEFAULT_GRAVITY`` and :class:`PayloadWarning`.

Frames: the payload is expressed in the model's tool frame, which is the mounting flange for
the built-in models (UR ``tool0``, KUKA ``FLANGE``, ABB ``tool0``). SI units (kg, m, kg·m²).
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from calibkit.core.errors import ModelError

#: Names of pinocchio's 10 dynamic parameters, in ``Inertia.toDynamicParameters`` order.
PHI_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx_o", "Ixy_o", "Iyy_o", "Ixz_o", "Iyz_o", "Izz_o")
#: The physical parameters reported (mass kg, CoM m, inertia about the CoM kg·m², flange axes).
PARAMETER_NAMES = ("mass", "com_x", "com_y", "com_z", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
PARAMETER_UNITS = {"mass": "kg", "com_x": "m", "com_y": "m", "com_z": "m", "Ixx": "kg m^2",
                   "Iyy": "kg m^2", "Izz": "kg m^2", "Ixy": "kg m^2", "Ixz": "kg m^2",
                   "Iyz": "kg m^2"}
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


class PayloadWarning(UserWarning):
    """Something in the payload data deserves attention but does not stop the fit."""


def _warn(msg: str, where: list | None = None) -> None:
    warnings.warn(msg, PayloadWarning, stacklevel=3)
    if where is not None:
        where.append(msg)

def _skew(v) -> np.ndarray:
    x, y, z = np.asarray(v, float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _sym_from_phi(p) -> np.ndarray:
    """Inertia matrix from the six entries [xx, xy, yy, xz, yz, zz] (pinocchio order)."""
    xx, xy, yy, xz, yz, zz = p
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], float)


@dataclass(frozen=True)
class InertialParameters:
    """The rigid-body inertial parameters of a payload, at the flange.

    Attributes
    ----------
    mass : float
        kg.
    com : (3,) array
        Centre of mass in the flange frame, m.
    inertia : (3, 3) array
        Inertia tensor about the centre of mass, flange axes, kg·m² (matrix entries, so
        ``inertia[0, 1]`` is ``-∫ x y dm``).
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", np.asarray(self.com, float).reshape(3).copy())
        I = np.asarray(self.inertia, float).reshape(3, 3)
        object.__setattr__(self, "inertia", 0.5 * (I + I.T))

    # ---- conversions
    @classmethod
    def from_phi(cls, phi) -> "InertialParameters":
        """From pinocchio's 10 dynamic parameters (inertia about the frame origin).

        A zero or negative mass cannot define a centre of mass: ModelError.
        """
        phi = np.asarray(phi, float).reshape(10)
        m = phi[0]
        if not m > 0:
            raise ModelError(f"A payload mass of {m:.4g} kg has no centre of mass.",
                             where="InertialParameters.from_phi",
                             fix="Use a physically consistent estimate (PayloadResult.params).")
        c = phi[1:4] / m
        S = _skew(c)
        Io = _sym_from_phi(phi[4:])
        return cls(m, c, Io - m * S.T @ S)

    @property
    def phi(self) -> np.ndarray:
        """(10,) pinocchio dynamic parameters (inertia about the flange origin)."""
        S = _skew(self.com)
        Io = self.inertia + self.mass * S.T @ S
        return np.concatenate([[self.mass], self.mass * self.com,
                               Io[[0, 0, 1, 0, 1, 2], [0, 1, 1, 2, 2, 2]]])

    @property
    def inertia_at_flange(self) -> np.ndarray:
        """(3, 3) inertia about the flange origin, flange axes, kg·m²."""
        S = _skew(self.com)
        return self.inertia + self.mass * S.T @ S

    @property
    def values(self) -> np.ndarray:
        """(10,) values in :data:`PARAMETER_NAMES` order (kg, m, kg·m²)."""
        I = self.inertia
        return np.array([self.mass, *self.com, I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2],
                         I[1, 2]])

    def to_pinocchio(self):
        """A ``pinocchio.Inertia`` (mass, lever = CoM, inertia about the CoM)."""
        import pinocchio as pin

        return pin.Inertia(self.mass, self.com.copy(), self.inertia.copy())

    @property
    def pseudo_inertia(self) -> np.ndarray:
        """(4, 4) pseudo-inertia ``[[Σ, h], [hᵀ, m]]``, ``Σ = ½ tr(Ī)·1 − Ī`` about the flange
        origin; positive definite exactly when the parameters are physically consistent."""
        Io = self.inertia_at_flange
        J = np.zeros((4, 4))
        J[:3, :3] = 0.5 * np.trace(Io) * np.eye(3) - Io
        J[:3, 3] = J[3, :3] = self.mass * self.com
        J[3, 3] = self.mass
        return J

    def principal_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """Principal moments about the CoM and the rotation to the principal axes.

        Of the 24 proper rotations that diagonalise the inertia, the one closest to the flange
        axes is returned, so an axis-aligned tool gives the identity (A = B = C = 0 in KUKA's
        load data).

        Returns
        -------
        moments : (3,) array
            kg·m², about the columns of ``R``.
        R : (3, 3) array
            principal2flange rotation (columns are the principal axes in flange coordinates).
        """
        w, V = np.linalg.eigh(self.inertia)
        best, best_tr = None, -np.inf
        for perm in itertools.permutations(range(3)):
            for signs in itertools.product((1.0, -1.0), repeat=3):
                R = V[:, perm] * np.array(signs)
                if np.linalg.det(R) < 0:
                    continue
                tr = np.trace(R)
                if tr > best_tr + 1e-12:
                    best, best_tr = (w[list(perm)], R), tr
        return best[0].copy(), best[1].copy()

    def consistency(self, tol: float = 1e-9) -> dict:
        """Physical-consistency checks.

        Returns
        -------
        dict
            ``mass_positive``, ``inertia_positive_definite`` (about the CoM),
            ``triangle_inequalities`` (each principal moment ≤ sum of the other two),
            ``pseudo_inertia_min_eig`` (its smallest eigenvalue, kg·m² or kg) and
            ``consistent`` (all of them, to ``tol`` relative to the larger of the largest
            moment and m·|c|², the round-off scale; a point mass is consistent).
        """
        w = np.linalg.eigvalsh(self.inertia)
        # round-off scale: the inertia about the CoM is a difference of terms of size m·|c|²
        scale = max(float(np.max(np.abs(w))), abs(self.mass) * float(self.com @ self.com),
                    1e-300)
        pd_ok = bool(w.min() > -tol * scale)
        tri = bool(all(w[i] <= w[(i + 1) % 3] + w[(i + 2) % 3] + tol * scale for i in range(3)))
        Jmin = float(np.linalg.eigvalsh(self.pseudo_inertia).min())
        out = {"mass_positive": bool(self.mass > 0), "inertia_positive_definite": pd_ok,
               "triangle_inequalities": tri, "pseudo_inertia_min_eig": Jmin}
        out["consistent"] = bool(out["mass_positive"] and pd_ok and tri)
        return out

    @property
    def is_physically_consistent(self) -> bool:
        return self.consistency()["consistent"]

    def to_dict(self) -> dict:
        """JSON-ready: ``mass_kg``, ``com_m`` (3), ``inertia_kgm2`` (3×3 about the CoM)."""
        return {"mass_kg": self.mass, "com_m": self.com.tolist(),
                "inertia_kgm2": self.inertia.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "InertialParameters":
        return cls(d["mass_kg"], d["com_m"], d["inertia_kgm2"])


def _phi_consistency(phi) -> dict:
    """:meth:`InertialParameters.consistency` of a raw φ that may have m ≤ 0."""
    phi = np.asarray(phi, float)
    if not phi[0] > 0:
        return {"mass_positive": False, "inertia_positive_definite": False,
                "triangle_inequalities": False, "pseudo_inertia_min_eig": float("nan"),
                "consistent": False}
    return InertialParameters.from_phi(phi).consistency()
