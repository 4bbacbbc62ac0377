"""The NumPy facade every robot shares: :class:`ParallelRobot`, the :class:`~pkmctl.robots.base.Robot`
protocol implemented once from a robot module's point kernels and a few class attributes.

A robot module holds its geometry and dynamics only: its parameter dataclasses, a frozen dataclass
robot deriving from :class:`ParallelRobot` (``kind``, ``code``, ``plate_mass``, ``n_joints``, ``axes``,
``vertical_axis``, ``statuses``, ``packed()``, ``sketch()``, ``mechanism()``) and these Numba point
kernels on the packed vector ``p`` and scalars (``n`` joints, ``m`` axes; each returns its values
then the status)::

    igm_point(p, X_1..X_m)                      -> q_1..q_n, status
    dgm_point(p, q_1..q_n)                      -> X_1..X_m, status
    kinematics_point(p, q.., q̇..)               -> X (m), J row-major (m·n), J̇q̇ (m), status
    jacobian_inverse_point(p, q..)              -> J⁻¹ row-major (n·m), status
    forward_dynamics_point(p, q.., q̇.., τ..)    -> q̈ (n), status
    simplified_dynamics_point(p, q.., q̇.., τ..) -> q̈ (n), status
    inverse_dynamics_point(p, q.., q̇.., q̈..)    -> τ (n), status
    configuration_status_point(p, q..)          -> status

with ``arm_gravity``, ``condition_number``, ``configuration`` and ``joint_reference`` in the array
form of :mod:`pkmctl.robots.base`. :mod:`pkmctl.robots.codegen` writes the rest of the contract
and the batch kernels this facade calls (``robots/adapters/<robot>.py``).

The model is the one the three robots share, an arm per joint and the platform as a point mass
(Par2's equation (2)): ``(I_a·1 + Jᵀ M_tot J) q̈ = τ + M_g l cos q − Jᵀ M_tot (J̇q̇ − g_vec) − f_v q̇``,
``T = ½ I_a ‖q̇‖² + ½ M_tot ‖Ẋ‖²``, ``V = −M_g l Σ sin q_i − M_tot g X_v`` (``X_v`` the vertical axis,
pointing down), and its regressor, linear in ``I_a,i``, ``f_v,i``, ``M_g`` and ``M_tot``.
"""

from __future__ import annotations

import importlib
from dataclasses import replace
from typing import ClassVar

import numpy as np

from pkmctl.errors import KinematicsError
from pkmctl.robots.base import OK, as_points, check_non_negative

__all__ = ["ParallelRobot", "adapters_of"]


def adapters_of(module_name: str):
    """The generated adapter module (``pkmctl.robots.adapters.<robot>``) of a robot module.

    Parameters
    ----------
    module_name : str
        The robot module's name, e.g. ``"pkmctl.robots.par2"``.
    """
    package, _, name = module_name.rpartition(".")
    return importlib.import_module(f"{package}.adapters.{name}")


def _from_dynamics(name: str, doc: str) -> property:
    """A read-only property returning the dynamics field or property ``name``."""
    return property(lambda self: getattr(self.dynamics, name), doc=doc)


class ParallelRobot:
    """The NumPy facade of a robot: validated input, the compiled batch kernels, errors naming the point.

    Attributes
    ----------
    statuses : dict of int to str
        What each status code of the robot's kernels means, as the end of a sentence.
    gravity_identifiable : bool
        Whether the regressor has an ``M_g`` column (False where gravity does not act on the arms).
    """

    kind: ClassVar[str]
    code: ClassVar[int]
    plate_mass: ClassVar[str]
    n_joints: ClassVar[int]
    axes: ClassVar[tuple[str, ...]]
    vertical_axis: ClassVar[int]
    statuses: ClassVar[dict]

    @property
    def kernels(self):
        """The robot's compiled contract and batch kernels (its module in ``pkmctl.robots.adapters``)."""
        return adapters_of(type(self).__module__)

    # -- the simplified model's parameters (defaults read the dynamics) ---------------------
    I_a = _from_dynamics("I_a", "Per-joint actuated inertia, kg·m².")
    M_tot = _from_dynamics("M_tot", "Mass moving with the platform, kg.")
    M_g = _from_dynamics("M_g", "Arm gravity coefficient, N (the gravity torque of joint ``i`` is "
                         "``M_g l cos q_i``).")
    f_v = _from_dynamics("f_v", "Viscous friction at each joint, N·m·s/rad.")
    gravity = _from_dynamics("g", "Gravity along the vertical axis (pointing down), m/s².")

    @property
    def arm_length(self) -> float:
        """Arm length ``l``, m."""
        return self.geometry.l

    gravity_identifiable = True

    def gravity_vector(self) -> np.ndarray:
        """``g_vec``: the gravity acceleration in the robot's axes, m/s², shape (m,)."""
        g = np.zeros(len(self.axes))
        g[self.vertical_axis] = self.gravity
        return g

    # -- copies ------------------------------------------------------------------------------
    def with_payload(self, payload: float):
        """A copy with ``payload`` kg added to the platform (the dynamics field :attr:`plate_mass`).

        Parameters
        ----------
        payload : float
            Added mass, kg (non-negative).
        """
        check_non_negative("payload", payload)
        return self.with_dynamics(**{self.plate_mass: getattr(self.dynamics, self.plate_mass) + payload})

    def with_dynamics(self, **changes):
        """A copy with fields of the dynamics replaced (validated).

        Parameters
        ----------
        **changes
            Dynamics fields and their new values (SI units).
        """
        return replace(self, dynamics=replace(self.dynamics, **changes))

    @classmethod
    def status_text(cls, code: int) -> str:
        """What a kernel status code means, as the end of a sentence naming the point.

        Parameters
        ----------
        code : int
            A status of the robot's kernels.
        """
        return cls.statuses.get(int(code), "is invalid")

    # -- input and errors --------------------------------------------------------------------
    def _rows(self, width: int, **arrays) -> tuple[list[np.ndarray], bool]:
        """The named arrays as (N, width) rows of one shape, and whether they were single points."""
        rows = [as_points(value, name, width) for name, value in arrays.items()]
        if len({arr.shape for arr, _ in rows}) != 1:
            got = ", ".join(str(np.shape(v)) for v in arrays.values())
            raise ValueError(f"{', '.join(arrays)} must have the same shape, got {got}")
        return [arr for arr, _ in rows], rows[0][1]

    def _check(self, status: np.ndarray, points: np.ndarray, joints: bool = True) -> None:
        """Raise :class:`KinematicsError` naming the first point whose status is not OK."""
        bad = np.flatnonzero(status != OK)
        if bad.size:
            i = bad[0]
            values = ", ".join(f"{v:.6g}" for v in points[i])
            where = f"configuration q = ({values}) rad" if joints else f"point X = ({values}) m"
            raise KinematicsError(f"{where} {self.status_text(status[i])}", index=int(i))

    # -- kinematics --------------------------------------------------------------------------
    def igm(self, X) -> np.ndarray:
        """Inverse geometric model ``q = IGM(X)`` in the robot's working mode.

        Parameters
        ----------
        X : array_like, shape (m,) or (N, m)
            Platform position(s), m.

        Returns
        -------
        ndarray, shape (n,) or (N, n)
            Joint angles, rad.

        Raises
        ------
        KinematicsError
            If a point is unreachable, singular or outside the assembly mode; the message names it.
        """
        X, single = as_points(X, "X", len(self.axes))
        Q = np.empty((X.shape[0], self.n_joints))
        self._check(self.kernels.igm_batch(self.packed(), X, Q), X, joints=False)
        return Q[0] if single else Q

    def dgm(self, q) -> np.ndarray:
        """Direct geometric model ``X = DGM(q)`` in the robot's assembly mode.

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.

        Returns
        -------
        ndarray, shape (m,) or (N, m)
            Platform position(s), m.

        Raises
        ------
        KinematicsError
            If the loop cannot close at a configuration (parallel singularity or beyond).
        """
        q, single = as_points(q, "q", self.n_joints)
        X = np.empty((q.shape[0], len(self.axes)))
        self._check(self.kernels.dgm_batch(self.packed(), q, X), q)
        return X[0] if single else X

    def _jacobians(self, q, inverse: bool) -> np.ndarray:
        q, single = as_points(q, "q", self.n_joints)
        n, m = self.n_joints, len(self.axes)
        J = np.empty((q.shape[0], n, m) if inverse else (q.shape[0], m, n))
        self._check(self.kernels.jacobian_batch(self.packed(), q, J, inverse), q)
        return J[0] if single else J

    def jacobian(self, q) -> np.ndarray:
        """Kinematic Jacobian ``J`` with ``Ẋ = J q̇``, m/rad; shape (m, n) or (N, m, n).

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        """
        return self._jacobians(q, False)

    def jacobian_inverse(self, q) -> np.ndarray:
        """Inverse Jacobian ``J⁻¹``, rad/m; shape (n, m) or (N, n, m).

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        """
        return self._jacobians(q, True)

    def jdot_qdot(self, q, qdot) -> np.ndarray:
        """The Cartesian acceleration term ``J̇ q̇``, m/s²; shape (m,) or (N, m).

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        qdot : array_like, same shape
            Joint rates, rad/s.
        """
        (q, qdot), single = self._rows(self.n_joints, q=q, qdot=qdot)
        out = np.empty((q.shape[0], len(self.axes)))
        self._check(self.kernels.jdot_qdot_batch(self.packed(), q, qdot, out), q)
        return out[0] if single else out

    def condition_number(self, q) -> np.ndarray:
        """2-norm condition number of ``J`` at ``q`` (scalar or shape (N,)).

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        """
        return np.linalg.cond(self.jacobian(q))

    # -- dynamics ----------------------------------------------------------------------------
    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia ``I_a·1 + Jᵀ M_tot J``, kg·m²; shape (n, n) or (N, n, n).

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        """
        J = self.jacobian(q)
        return self.I_a * np.eye(self.n_joints) + self.M_tot * np.swapaxes(J, -1, -2) @ J

    def forward_dynamics(self, q, qdot, tau) -> np.ndarray:
        """Joint accelerations of the full model, rad/s²; same shape as ``q``.

        Parameters
        ----------
        q : array_like, shape (n,) or (N, n)
            Joint angles, rad.
        qdot : array_like, same shape
            Joint rates, rad/s.
        tau : array_like, same shape
            Joint torques, N·m.
        """
        (q, qdot, tau), single = self._rows(self.n_joints, q=q, qdot=qdot, tau=tau)
        qdd = np.empty_like(q)
        self._check(self.kernels.forward_dynamics_batch(self.packed(), q, qdot, tau, qdd), q)
        return qdd[0] if single else qdd

    def inverse_dynamics(self, q, qdot, qddot) -> np.ndarray:
        """Torques (N·m) of the full model that produce ``qddot`` at ``(q, qdot)``; rows (N, n).

        ``τ = (I_a·1 + Jᵀ M_tot J) q̈ − M_g l cos q + M_tot Jᵀ(J̇q̇ − g_vec) + f_v q̇``.

        Parameters
        ----------
        q, qdot, qddot : array_like, shape (n,) or (N, n)
            Joint angles (rad), rates (rad/s) and accelerations (rad/s²).
        """
        (q, qdot, qddot), _ = self._rows(self.n_joints, q=q, qdot=qdot, qddot=qddot)
        J = self.jacobian(q)
        cart = self.jdot_qdot(q, qdot) - self.gravity_vector()
        return (np.einsum("nij,nj->ni", self.inertia(q), qddot) - self.M_g * self.arm_length * np.cos(q)
                + self.M_tot * np.einsum("nji,nj->ni", J, cart) + self.f_v * qdot)

    def energy(self, q, qdot) -> float:
        """Kinetic plus potential energy, J (the vertical axis pointing down).

        Parameters
        ----------
        q : array_like, shape (n,)
            Joint angles, rad.
        qdot : array_like, shape (n,)
            Joint rates, rad/s.
        """
        q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
        X = self.dgm(q)
        Xdot = self.jacobian(q) @ qdot
        kinetic = 0.5 * self.I_a * qdot @ qdot + 0.5 * self.M_tot * Xdot @ Xdot
        potential = (-self.M_g * self.arm_length * np.sum(np.sin(q))
                     - self.M_tot * self.gravity * X[self.vertical_axis])
        return float(kinetic + potential)

    # -- identification ----------------------------------------------------------------------
    def nominal_parameters(self) -> np.ndarray:
        """The simplified model's ``a = [I_a (n entries), f_v, M_g]`` (the Dual Mode's (16))."""
        return np.array([self.I_a] * self.n_joints + [self.f_v, self.M_g])

    def regressor_names(self) -> tuple[str, ...]:
        """Base parameters of :meth:`regressor`: per-joint ``I_a`` and ``f_v``, ``M_g`` (where gravity
        acts on the arms), ``M_tot``."""
        joints = range(1, self.n_joints + 1)
        gravity = ("M_g",) if self.gravity_identifiable else ()
        return (*(f"I_a{i}" for i in joints), *(f"f_v{i}" for i in joints), *gravity, "M_tot")

    def base_parameters(self) -> np.ndarray:
        """True values of the :meth:`regressor` parameters (kg·m², N·m·s/rad, N, kg)."""
        gravity = [self.M_g] if self.gravity_identifiable else []
        return np.array([self.I_a] * self.n_joints + [self.f_v] * self.n_joints + gravity + [self.M_tot])

    def regressor(self, q, qdot, qddot) -> np.ndarray:
        """Regressor ``W`` of the full model, ``τ = W θ`` with θ the :meth:`base_parameters`; (N, n, p).

        Joint ``i`` obeys ``τ_i = I_a,i q̈_i + f_v,i q̇_i − M_g l cos q_i + M_tot [Jᵀ(Ẍ − g_vec)]_i`` with
        ``Ẍ = J q̈ + J̇ q̇``.

        Parameters
        ----------
        q, qdot, qddot : array_like, shape (n,) or (N, n)
            Joint angles (rad), rates (rad/s) and accelerations (rad/s²).
        """
        n = self.n_joints
        (q, qdot, qddot), _ = self._rows(n, q=q, qdot=qdot, qddot=qddot)
        J = self.jacobian(q).reshape(q.shape[0], len(self.axes), n)
        Xdd = np.einsum("nij,nj->ni", J, qddot) + self.jdot_qdot(q, qdot).reshape(q.shape[0], -1)
        Xdd = Xdd - self.gravity_vector()
        W = np.zeros((q.shape[0], n, len(self.regressor_names())))
        for i in range(n):
            W[:, i, i] = qddot[:, i]
            W[:, i, n + i] = qdot[:, i]
        if self.gravity_identifiable:
            W[:, :, 2 * n] = -self.arm_length * np.cos(q)
        W[:, :, -1] = np.einsum("nji,nj->ni", J, Xdd)
        return W
