"""Metrics of a run, as defined in the README ("Metrics").

Let n_k be the contact normal at tick k, F_n = n_k^T F_e and F_dn = n_k^T F_d the true and
desired normal forces [N], events the start, every reference step and every stiffness switch.

- ``force_rms_n``: RMS of |F_d - F_e| over the run, excluding ``settle_window_s`` after
  each event [N] (a lost contact counts with its full error).
- ``settling_s``: per event, the time after it until |F_dn - F_n| stays within
  ``force_band_n`` up to the next event (None when it never does) [s].
- ``free_rms_m`` / ``free_max_m``: RMS and max of the position error along the free axis,
  a^T (X_d - X) [m], over the whole run.
- ``peak_force_n``: max |F_e| over the run [N].
- ``v_rms_n``: RMS of |v| over the run [N].
- ``final_penetration_m``: signed distance of X into the surface at the last tick [m]
  (negative: off the surface; simulation 1 should end at 0, resting on the real wall).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from puma_force_ros.core.simulator import SimulationResult

__all__ = ['compute_metrics', 'metrics_from_signals']


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values * values))) if values.size else float('nan')


def metrics_from_signals(
    t: np.ndarray,
    signals: dict[str, np.ndarray],
    events: tuple[float, ...],
    force_band_n: float,
    settle_window_s: float,
    free_axis: np.ndarray,
) -> dict[str, Any]:
    """The metrics from raw signal arrays (used for offline results and recorded logs).

    Parameters
    ----------
    t : ndarray, (N,)
        Tick times [s].
    signals : dict
        Needs 'f_e', 'f_d', 'normal', 'x', 'x_d', 'v', each (N, 3); 'penetration' (N,)
        is used when present.
    events : tuple of float
        Event times [s], sorted, the first 0.
    force_band_n, settle_window_s : float
        Band [N] and excluded window [s].
    free_axis : ndarray, (3,)
        Unit free direction.
    """
    f_e, f_d, normal = signals['f_e'], signals['f_d'], signals['normal']
    f_n = np.einsum('ij,ij->i', normal, f_e)
    f_dn = np.einsum('ij,ij->i', normal, f_d)
    err_n = f_dn - f_n
    err = np.linalg.norm(f_d - f_e, axis=1)
    mask = np.ones(t.shape, dtype=bool)
    for ev in events:
        mask &= ~((t >= ev) & (t < ev + settle_window_s))
    settling: list[dict[str, Any]] = []
    bounds = [*events, float(t[-1]) + (t[1] - t[0] if t.size > 1 else 0.0)]
    for ev, nxt in zip(bounds, bounds[1:]):
        window = (t >= ev) & (t < nxt)
        idx = np.flatnonzero(window)
        if idx.size == 0:
            continue
        outside = np.flatnonzero(np.abs(err_n[idx]) > force_band_n)
        if outside.size == 0:
            settle: float | None = 0.0
        elif outside[-1] == idx.size - 1:
            settle = None
        else:
            settle = float(t[idx[outside[-1] + 1]] - ev)
        settling.append({'event_s': float(ev), 'settling_s': settle})
    free = (signals['x_d'] - signals['x']) @ np.asarray(free_axis)
    return {
        'force_rms_n': _rms(err[mask]),
        'settling': settling,
        'max_settling_s': _max_settling(settling),
        'free_rms_m': _rms(free),
        'free_max_m': float(np.max(np.abs(free))),
        'peak_force_n': float(np.max(np.linalg.norm(f_e, axis=1))),
        'v_rms_n': _rms(np.linalg.norm(signals['v'], axis=1)),
        'final_penetration_m': (float(signals['penetration'][-1])
                                if 'penetration' in signals else None),
        'force_band_n': float(force_band_n),
    }


def _max_settling(settling: list[dict[str, Any]]) -> float | None:
    """Largest settling time over the events; None when any event never settles."""
    values = [s['settling_s'] for s in settling]
    if any(v is None for v in values):
        return None
    return max(values) if values else 0.0


def compute_metrics(result: SimulationResult) -> dict[str, Any]:
    """The metrics of an offline ``SimulationResult``."""
    sc = result.scenario
    m = metrics_from_signals(
        result.t,
        result.signals,
        sc.event_times(),
        sc.metrics.force_band_n,
        sc.metrics.settle_window_s,
        sc.metrics.free_axis,
    )
    m['scenario'] = sc.name
    m['controller'] = sc.controller.kind
    m['saturations'] = result.saturations
    return m
