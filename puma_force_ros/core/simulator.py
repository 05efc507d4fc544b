"""The offline closed-loop simulator: the same step functions the node graph runs, in a loop.

One control tick k (t_k = k T_e), in the order the lockstep graph executes it:

1. plant: the state (q, qd) at t_k and the true contact force F_e(t_k)
   (/joint_states, /contact/wrench);
2. ft_sensor: the measured force from the true one (/ft_sensor/wrench);
3. trajectory: the reference at t_k (/reference/*);
4. controller: torques from the tick-k inputs (/effort_controller/commands);
5. plant: integrate from t_k to t_k+1 holding the torque.

``TickLoop`` holds the four core objects and performs exactly these steps; the nodes wrap the
same objects, so a lockstep graph run reproduces ``simulate`` sample for sample.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from puma_force_ros import graph
from puma_force_ros.core.control import ForcePositionController
from puma_force_ros.core.metrics import compute_metrics
from puma_force_ros.core.plant import Plant
from puma_force_ros.core.scenario import Scenario
from puma_force_ros.core.sensor import FtSensorModel

__all__ = ['SIGNALS', 'SimulationResult', 'TickLoop', 'simulate']

# name -> (shape per sample, unit) of every recorded signal (the graph's signal table)
SIGNALS: dict[str, tuple[tuple[int, ...], str]] = {
    s.name: (s.shape, s.unit) for s in graph.SIGNALS}


@dataclass(init=False, eq=False)
class SimulationResult:
    """Every signal of a run against time, sampled at the control ticks.

    Built as ``SimulationResult(scenario, t, signals, saturations)``; each signal of
    ``SIGNALS`` is a typed attribute, None when the run (e.g. a partial log) lacks it.
    ``tau_command`` is the controller's torque, ``tau`` the one the plant applied
    (saturated).

    Attributes
    ----------
    scenario : Scenario
        What was run.
    t : ndarray, (N,)
        Tick times [s].
    saturations : int
        Ticks whose torque had to be clipped.
    q, qd, tau, ... : ndarray or None
        (N, 3) or (N,) arrays named, shaped and with the units of ``SIGNALS``.
    """

    scenario: Scenario
    t: np.ndarray
    saturations: int
    q: np.ndarray | None
    qd: np.ndarray | None
    tau: np.ndarray | None
    tau_command: np.ndarray | None
    x: np.ndarray | None
    xd: np.ndarray | None
    x_d: np.ndarray | None
    xd_d: np.ndarray | None
    xdd_d: np.ndarray | None
    x_c: np.ndarray | None
    dx: np.ndarray | None
    f_e: np.ndarray | None
    f_meas: np.ndarray | None
    f_d: np.ndarray | None
    force_error: np.ndarray | None
    v: np.ndarray | None
    phi: np.ndarray | None
    weight_norms: np.ndarray | None
    normal: np.ndarray | None
    stiffness: np.ndarray | None
    penetration: np.ndarray | None

    def __init__(
        self,
        scenario: Scenario,
        t: np.ndarray,
        signals: Mapping[str, np.ndarray] | None = None,
        saturations: int = 0,
    ) -> None:
        self.scenario = scenario
        self.t = np.asarray(t, dtype=float)
        self.saturations = int(saturations)
        given = dict(signals or {})
        unknown = sorted(set(given) - set(SIGNALS))
        if unknown:
            raise ValueError(f'unknown signals {unknown}; known: {list(SIGNALS)}.')
        n = self.t.shape[0]
        for name, (shape, _) in SIGNALS.items():
            value = given.get(name)
            if value is not None:
                value = np.asarray(value)
                if value.shape != (n, *shape):
                    raise ValueError(
                        f'signal {name!r} must have shape {(n, *shape)}, got {value.shape}.'
                    )
            setattr(self, name, value)

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """The signals present, by name, in ``SIGNALS`` order."""
        return {name: getattr(self, name) for name in SIGNALS
                if getattr(self, name) is not None}

    @property
    def controller_kind(self) -> str:
        """'classical' or 'neural'."""
        return self.scenario.controller.kind

    def metrics(self) -> dict[str, object]:
        """The run's metrics (see ``puma_force_ros.core.metrics``)."""
        return compute_metrics(self)


class TickLoop:
    """The four core objects of a run and the tick order of the module docstring.

    Parameters
    ----------
    scenario : Scenario
        The run to perform.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.plant = Plant(scenario.plant, scenario.environment,
                           scenario.initial_joint_positions())
        self.sensor = FtSensorModel(scenario.sensor)
        self.controller = ForcePositionController(scenario.controller)
        self.reference = scenario.reference

    def tick_time(self, k: int) -> float:
        """t_k [s]."""
        return k * self.scenario.control_period_s


def simulate(
    scenario: Scenario,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run a scenario offline and return every signal.

    Parameters
    ----------
    scenario : Scenario
        The experiment.
    controller : {'classical', 'neural'} or None
        Override of the scenario's control law.
    progress : callable or None
        Called as ``progress(k, n_ticks)`` now and then.
    """
    if controller is not None:
        scenario = scenario.with_controller(controller)
    loop = TickLoop(scenario)
    plant, sensor, ctrl, reference = loop.plant, loop.sensor, loop.controller, loop.reference
    n = scenario.ticks
    te = scenario.control_period_s
    out = {name: np.zeros((n, *shape)) for name, (shape, _) in SIGNALS.items()}
    t = np.arange(n) * te
    every = max(1, n // 100)
    for k in range(n):
        tk = loop.tick_time(k)
        contact = plant.contact()
        f_meas = sensor.measure(contact.force)
        ref = reference.sample(tk)
        o = ctrl.step(plant.q, plant.qd, f_meas, ref)
        out['q'][k] = plant.q
        out['qd'][k] = plant.qd
        out['f_e'][k] = contact.force
        out['normal'][k] = contact.normal
        out['stiffness'][k] = contact.stiffness_n_per_m
        out['penetration'][k] = contact.penetration_m
        out['f_meas'][k] = f_meas
        out['x_d'][k] = ref.x_d
        out['xd_d'][k] = ref.xd_d
        out['xdd_d'][k] = ref.xdd_d
        out['f_d'][k] = ref.f_d
        out['x'][k] = o.x
        out['xd'][k] = o.xd
        out['x_c'][k] = o.x_c
        out['dx'][k] = o.dx
        out['force_error'][k] = o.force_error
        out['v'][k] = o.v
        out['phi'][k] = o.phi
        out['weight_norms'][k] = o.weight_norms
        out['tau_command'][k] = o.tau
        out['tau'][k] = plant.advance(o.tau, te)
        if progress is not None and k % every == 0:
            progress(k, n)
    if progress is not None:
        progress(n, n)
    return SimulationResult(scenario, t, out, plant.saturations)
