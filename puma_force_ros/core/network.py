"""The online neural compensator of the paper's section 5 (eqs. 35-39).

A 12-6-3 feed-forward network, trained online by back-propagation with momentum, once per
control period, on the training signal v (the closed-loop residual):

    input   x = s * [X_c, Xdot_d, Xddot_d, F_e]            (12,)  s: per-group input scale
    hidden  Y = f(x W1 + b1),  f(a) = (1 - e^-a)/(1 + e^-a) = tanh(a/2)     (n_H,)
    output  phi = Y W2 + b2                                (3,)  [N] (added to U, eq. 31)

    dW2 = eta Y^T v + mu dW2,           db2 = eta v + mu db2
    delta = 0.5 (1 - Y^2) * (W2 v)      (f' = 0.5 (1 - f^2); the paper prints (1 - Y)^2)
    dW1 = eta x^T delta + mu dW1,       db1 = eta delta + mu db1

With every weight zero (the paper's algorithm) the hidden outputs are f(0) = 0 and delta is
zero, so only b2 ever moves: the "network" is a momentum-filtered integral of v. A seeded
small random initialisation is offered as well.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from puma_force_ros.errors import ConfigurationError
from puma_force_ros.schema import choices, default

__all__ = ['NetworkConfig', 'NeuralCompensator']

N_INPUTS = 12
N_OUTPUTS = 3
INIT_MODES = choices('controller', 'network.init')
_C = 'controller'


@dataclass(frozen=True)
class NetworkConfig:
    """Settings of the compensator.

    Parameters
    ----------
    hidden_units : int
        n_H, number of hidden units (paper: 6).
    learning_rate : float
        eta (paper: 8e-4).
    momentum : float
        mu, in [0, 1) (paper: 0.9).
    init : {'zero', 'random'}
        Weight initialisation.
    init_scale : float
        Standard deviation of the random initial weights.
    seed : int
        Seed of the random initialisation.
    input_scale : tuple of 4 floats
        Multipliers of the input groups [X_c, Xdot_d, Xddot_d, F_e] (units 1/m, s/m,
        s^2/m, 1/N) that bring them to comparable magnitudes.
    output_limit : float
        Bound on each component of phi [N]; the compensator can never command more.
    """

    hidden_units: int = default(_C, 'network.hidden_units')
    learning_rate: float = default(_C, 'network.learning_rate')
    momentum: float = default(_C, 'network.momentum')
    init: str = default(_C, 'network.init')
    init_scale: float = default(_C, 'network.init_scale')
    seed: int = default(_C, 'network.seed')
    input_scale: tuple[float, float, float, float] = default(_C, 'network.input_scale')
    output_limit: float = default(_C, 'network.output_limit')

    def __post_init__(self) -> None:
        if int(self.hidden_units) < 1:
            raise ConfigurationError(
                f'network hidden_units must be at least 1, got {self.hidden_units}.'
            )
        if not (math.isfinite(self.learning_rate) and self.learning_rate >= 0.0):
            raise ConfigurationError(
                f'network learning_rate must be finite and >= 0, got {self.learning_rate}.'
            )
        if not 0.0 <= self.momentum < 1.0:
            raise ConfigurationError(
                f'network momentum must lie in [0, 1), got {self.momentum}.'
            )
        if self.init not in INIT_MODES:
            raise ConfigurationError(
                f'network init must be one of {INIT_MODES}, got {self.init!r}.'
            )
        scale = tuple(float(s) for s in self.input_scale)
        if len(scale) != 4 or not all(math.isfinite(s) for s in scale):
            raise ConfigurationError(
                'network input_scale must hold 4 finite numbers (X_c, Xdot_d, Xddot_d, F_e), '
                f'got {list(self.input_scale)}.'
            )
        if not self.output_limit > 0.0:
            raise ConfigurationError(
                f'network output_limit must be positive, got {self.output_limit} N.'
            )
        object.__setattr__(self, 'input_scale', scale)
        object.__setattr__(self, 'hidden_units', int(self.hidden_units))


class NeuralCompensator:
    """The online-trained compensator; see the module docstring for the equations.

    Parameters
    ----------
    config : NetworkConfig
        Sizes, rates and initialisation.
    """

    def __init__(self, config: NetworkConfig = NetworkConfig()) -> None:
        self._config = config
        self._scale = np.repeat(np.asarray(config.input_scale), 3)
        self.resets = 0
        self.reset()

    @property
    def config(self) -> NetworkConfig:
        """The settings this compensator was built with."""
        return self._config

    def set_rates(self, learning_rate: float, momentum: float) -> None:
        """Change eta and mu live (validated like the configuration), keeping the weights."""
        from dataclasses import replace

        self._config = replace(self._config, learning_rate=learning_rate, momentum=momentum)

    def reset(self) -> None:
        """Return to the initial weights and clear the momentum terms."""
        n_h = self._config.hidden_units
        if self._config.init == 'random':
            rng = np.random.default_rng(self._config.seed)
            s = self._config.init_scale
            self.w1 = rng.normal(0.0, s, (N_INPUTS, n_h))
            self.b1 = rng.normal(0.0, s, n_h)
            self.w2 = rng.normal(0.0, s, (n_h, N_OUTPUTS))
            self.b2 = np.zeros(N_OUTPUTS)
        else:
            self.w1 = np.zeros((N_INPUTS, n_h))
            self.b1 = np.zeros(n_h)
            self.w2 = np.zeros((n_h, N_OUTPUTS))
            self.b2 = np.zeros(N_OUTPUTS)
        self._dw1 = np.zeros_like(self.w1)
        self._db1 = np.zeros_like(self.b1)
        self._dw2 = np.zeros_like(self.w2)
        self._db2 = np.zeros_like(self.b2)

    def inputs(
        self, x_c: np.ndarray, xd_d: np.ndarray, xdd_d: np.ndarray, f_e: np.ndarray
    ) -> np.ndarray:
        """The scaled input vector (12,) from X_c [m], Xdot_d [m/s], Xddot_d [m/s^2], F_e [N]."""
        out: np.ndarray = np.concatenate((x_c, xd_d, xdd_d, f_e)) * self._scale
        return out

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hidden outputs Y (n_H,) and the bounded output phi (3,) [N] for scaled input x."""
        hidden = np.tanh(0.5 * (x @ self.w1 + self.b1))
        phi = hidden @ self.w2 + self.b2
        limit = self._config.output_limit
        return hidden, np.clip(phi, -limit, limit)

    def update(self, x: np.ndarray, hidden: np.ndarray, v: np.ndarray) -> bool:
        """One back-propagation step with momentum towards reducing ``v`` (3,) [N].

        Returns False, keeps the previous weights and counts a reset, when the new weights
        would not be finite (the compensator never runs away into NaN).
        """
        eta, mu = self._config.learning_rate, self._config.momentum
        delta = 0.5 * (1.0 - hidden * hidden) * (self.w2 @ v)
        dw2 = eta * np.outer(hidden, v) + mu * self._dw2
        db2 = eta * v + mu * self._db2
        dw1 = eta * np.outer(x, delta) + mu * self._dw1
        db1 = eta * delta + mu * self._db1
        w1, b1, w2, b2 = self.w1 + dw1, self.b1 + db1, self.w2 + dw2, self.b2 + db2
        if not (
            np.isfinite(w1).all()
            and np.isfinite(b1).all()
            and np.isfinite(w2).all()
            and np.isfinite(b2).all()
        ):
            self.resets += 1
            self._dw1[:] = 0.0
            self._db1[:] = 0.0
            self._dw2[:] = 0.0
            self._db2[:] = 0.0
            return False
        self.w1, self.b1, self.w2, self.b2 = w1, b1, w2, b2
        self._dw1, self._db1, self._dw2, self._db2 = dw1, db1, dw2, db2
        return True

    def weight_norms(self) -> np.ndarray:
        """Frobenius norms (3,) of [W1, W2, (b1, b2)]."""
        return np.array(
            [
                np.linalg.norm(self.w1),
                np.linalg.norm(self.w2),
                math.sqrt(float(self.b1 @ self.b1 + self.b2 @ self.b2)),
            ]
        )
