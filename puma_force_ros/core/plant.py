"""The true plant: the arm in contact with the environment, integrated with a fixed step.

    tau = M(q) qdd + C(q, qd) qd + g(q) + tau_f(qd) + J(q)^T F_e(t, X(q))        (eqs. 1, 17)

The torque is held constant over each control period (zero-order hold) and the state is
advanced by ``n = T_e / h`` fixed steps of the chosen integrator. Torques are saturated at
the configured limits; a non-finite torque is refused and a non-finite state is never
accepted (``PlantDivergedError``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from puma_force_ros.core.environment import Contact, ContactEnvironment
from puma_force_ros.core.model import ArmParameters, Puma3Arm
from puma_force_ros.errors import ConfigurationError, PlantDivergedError
from puma_force_ros.schema import choices, default

__all__ = ['INTEGRATORS', 'Plant', 'PlantConfig']

INTEGRATORS = choices('plant', 'integrator')


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the true plant.

    Parameters
    ----------
    arm : ArmParameters
        True tool mass, friction, rotor inertia.
    step_s : float
        Integration step h [s].
    integrator : {'rk4', 'semi_implicit_euler'}
        Fixed-step scheme.
    torque_limit_n_m : tuple of 3 floats
        Saturation of each joint torque [N m].
    """

    arm: ArmParameters = ArmParameters()
    step_s: float = default('plant', 'plant_step_s')
    integrator: str = default('plant', 'integrator')
    torque_limit_n_m: tuple[float, float, float] = default('plant', 'torque_limit_n_m')

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_s) and self.step_s > 0.0):
            raise ConfigurationError(f'plant step_s must be positive, got {self.step_s} s.')
        if self.integrator not in INTEGRATORS:
            raise ConfigurationError(
                f'plant integrator must be one of {INTEGRATORS}, got {self.integrator!r}.'
            )
        limits = tuple(float(v) for v in self.torque_limit_n_m)
        if len(limits) != 3 or not all(v > 0.0 for v in limits):
            raise ConfigurationError(
                f'torque_limit_n_m must hold 3 positive numbers [N m], got {list(limits)}.'
            )
        object.__setattr__(self, 'torque_limit_n_m', limits)


class Plant:
    """State and integration of the true arm + environment.

    Parameters
    ----------
    config : PlantConfig
        Arm, step, integrator and limits.
    environment : ContactEnvironment
        The true surface and stiffness.
    q0, qd0 : array_like, (3,)
        Initial joint positions [rad] and velocities [rad/s].
    """

    def __init__(
        self,
        config: PlantConfig,
        environment: ContactEnvironment,
        q0: np.ndarray,
        qd0: np.ndarray | None = None,
    ) -> None:
        self._config = config
        self._arm = Puma3Arm(config.arm)
        self._env = environment
        self._limit = np.asarray(config.torque_limit_n_m)
        self.saturations = 0
        self.reset(q0, qd0)

    @property
    def config(self) -> PlantConfig:
        """The settings in force."""
        return self._config

    @property
    def arm(self) -> Puma3Arm:
        """The true arm model."""
        return self._arm

    @property
    def environment(self) -> ContactEnvironment:
        """The true environment."""
        return self._env

    def reset(self, q0: np.ndarray, qd0: np.ndarray | None = None) -> None:
        """Set the state and the time back to 0."""
        q = np.array(q0, dtype=float)
        qd = np.zeros(3) if qd0 is None else np.array(qd0, dtype=float)
        if q.shape != (3,) or qd.shape != (3,) or not (
            np.isfinite(q).all() and np.isfinite(qd).all()
        ):
            raise ConfigurationError(
                f'initial joint state must be two finite 3-vectors, got q0={q0!r}, qd0={qd0!r}.'
            )
        self.q, self.qd, self.t = q, qd, 0.0
        self._step_index = 0

    def contact(self) -> Contact:
        """The contact at the current state and time."""
        return self._env.contact(self.t, self._arm.fkine(self.q))

    def brake_torque(self, damping_n_m_s: float) -> np.ndarray:
        """The safe holding torque (3,) [N m]: true gravity plus joint damping, saturated.

        ``tau = g(q) - damping qd``: what the plant applies when commands stop, so the arm
        neither falls nor keeps moving.
        """
        return np.clip(self._arm.gravload(self.q) - damping_n_m_s * self.qd, -self._limit,
                       self._limit)

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Clip ``tau`` (3,) [N m] to the limits, counting the ticks that needed it."""
        clipped = np.clip(tau, -self._limit, self._limit)
        if not np.array_equal(clipped, tau):
            self.saturations += 1
        return clipped

    def advance(self, tau: np.ndarray, duration_s: float) -> np.ndarray:
        """Hold ``tau`` (3,) [N m] for ``duration_s`` [s]; returns the torque applied.

        Raises
        ------
        ValueError
            When ``tau`` is not a finite 3-vector (nothing is integrated).
        PlantDivergedError
            When the integration leaves the finite numbers (the state is left as it was).
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not np.isfinite(tau).all():
            raise ValueError(f'joint torque must be a finite 3-vector [N m], got {tau!r}.')
        tau = self.saturate(tau)
        h = self._config.step_s
        n = max(1, round(duration_s / h))
        # The inner loop runs on plain floats: numpy's per-call overhead on 3-vectors would
        # cost several times the model itself.
        q1, q2, q3 = self.q.tolist()
        v1, v2, v3 = self.qd.tolist()
        t1, t2, t3 = tau.tolist()
        wrist = self._arm.wrist_floats
        accel = self._arm.accel_floats
        force = self._env.force_floats

        def f(t: float, a1: float, a2: float, a3: float, b1: float, b2: float,
              b3: float) -> tuple[float, float, float]:
            fx, fy, fz = force(t, *wrist(a1, a2, a3))
            return accel(a1, a2, a3, b1, b2, b3, t1, t2, t3, fx, fy, fz)

        k0 = self._step_index
        if self._config.integrator == 'rk4':
            h2, h6 = 0.5 * h, h / 6.0
            for i in range(n):
                t = (k0 + i) * h
                a1, a2, a3 = f(t, q1, q2, q3, v1, v2, v3)
                p1, p2, p3 = q1 + h2 * v1, q2 + h2 * v2, q3 + h2 * v3
                u1, u2, u3 = v1 + h2 * a1, v2 + h2 * a2, v3 + h2 * a3
                b1, b2, b3 = f(t + h2, p1, p2, p3, u1, u2, u3)
                r1, r2, r3 = q1 + h2 * u1, q2 + h2 * u2, q3 + h2 * u3
                w1, w2, w3 = v1 + h2 * b1, v2 + h2 * b2, v3 + h2 * b3
                c1, c2, c3 = f(t + h2, r1, r2, r3, w1, w2, w3)
                s1, s2, s3 = q1 + h * w1, q2 + h * w2, q3 + h * w3
                z1, z2, z3 = v1 + h * c1, v2 + h * c2, v3 + h * c3
                d1, d2, d3 = f(t + h, s1, s2, s3, z1, z2, z3)
                q1 += h6 * (v1 + 2.0 * u1 + 2.0 * w1 + z1)
                q2 += h6 * (v2 + 2.0 * u2 + 2.0 * w2 + z2)
                q3 += h6 * (v3 + 2.0 * u3 + 2.0 * w3 + z3)
                v1 += h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
                v2 += h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
                v3 += h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        else:
            for i in range(n):
                a1, a2, a3 = f((k0 + i) * h, q1, q2, q3, v1, v2, v3)
                v1, v2, v3 = v1 + h * a1, v2 + h * a2, v3 + h * a3
                q1, q2, q3 = q1 + h * v1, q2 + h * v2, q3 + h * v3
        q, qd = np.array((q1, q2, q3)), np.array((v1, v2, v3))
        t = (k0 + n) * h
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise PlantDivergedError(
                f'the plant state became non-finite at t = {t:.6f} s under tau = {tau}; '
                'the step was not applied. Check the gains and the torque limits.'
            )
        self.q, self.qd, self.t = q, qd, t
        self._step_index = k0 + n
        return tau
