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

__all__ = ['INTEGRATORS', 'Plant', 'PlantConfig']

INTEGRATORS = ('rk4', 'semi_implicit_euler')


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
    step_s: float = 0.001
    integrator: str = 'rk4'
    torque_limit_n_m: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)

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

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Clip ``tau`` (3,) [N m] to the limits, counting the ticks that needed it."""
        clipped = np.clip(tau, -self._limit, self._limit)
        if not np.array_equal(clipped, tau):
            self.saturations += 1
        return clipped

    def _accel(self, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        f_e = self._env.force(t, self._arm.fkine(q))
        return self._arm.accel(q, qd, tau, f_e)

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
        q, qd, t = self.q, self.qd, self.t
        accel = self._accel
        if self._config.integrator == 'rk4':
            for _ in range(n):
                k1v = accel(t, q, qd, tau)
                q2, qd2 = q + 0.5 * h * qd, qd + 0.5 * h * k1v
                k2v = accel(t + 0.5 * h, q2, qd2, tau)
                q3, qd3 = q + 0.5 * h * qd2, qd + 0.5 * h * k2v
                k3v = accel(t + 0.5 * h, q3, qd3, tau)
                q4, qd4 = q + h * qd3, qd + h * k3v
                k4v = accel(t + h, q4, qd4, tau)
                q = q + (h / 6.0) * (qd + 2.0 * qd2 + 2.0 * qd3 + qd4)
                qd = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
                self._step_index += 1
                t = self._step_index * h
        else:
            for _ in range(n):
                qd = qd + h * accel(t, q, qd, tau)
                q = q + h * qd
                self._step_index += 1
                t = self._step_index * h
        if not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise PlantDivergedError(
                f'the plant state became non-finite at t = {t:.6f} s under tau = {tau}; '
                'the step was not applied. Check the gains and the torque limits.'
            )
        self.q, self.qd, self.t = q, qd, t
        return tau
