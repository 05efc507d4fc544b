"""Reproduce the README's result tables and figures.

    python scripts/paper_results.py [--out docs]

1. every shipped scenario with the classical and the neural controller: metrics table
   (docs/results/metrics.md, .json) and figures (docs/figures/<scenario>_*.png);
2. the neural scheme's open choices on the robust scenarios: zero vs random initial weights,
   consistent vs printed training signal (docs/results/variants.md);
3. how the force oscillation grows or decays past the Routh limit in the sampled loop
   (docs/results/stability.md): the ratio of its envelope over [3, 4) s to that over
   [1, 2) s, with a bilateral spring; above 1 it grows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
import sys
from typing import Any

import numpy as np

from puma_force_ros.core.environment import ContactEnvironment, StiffnessProfile
from puma_force_ros.core.scenario import Scenario, build_scenario
from puma_force_ros.core.simulator import simulate
from puma_force_ros.parameters import list_scenarios, scenario_parameters
from puma_force_ros.plots import plot_results

PAPER = ('wall_step', 'wall_step_robust', 'tilted_circle', 'tilted_circle_robust',
         'sine_surface', 'sine_surface_robust', 'tilted_circle_inplane',
         'tilted_circle_inplane_robust')


def _fmt(value: Any, scale: float = 1.0, digits: int = 2) -> str:
    if value is None:
        return 'never'
    if isinstance(value, float) and np.isnan(value):
        return 'n/a'
    return f'{scale * value:.{digits}f}'


def _settling_cells(m: dict[str, Any]) -> str:
    return ' / '.join(_fmt(s['settling_s']) for s in m['settling'])


def metrics_table(rows: list[dict[str, Any]]) -> str:
    head = ('| scenario | controller | force RMS settled [N] | settling per event [s] | '
            'peak force [N] | free-axis RMS [mm] | free-axis max [mm] | RMS v [N] | '
            'final penetration [mm] |')
    lines = [head, '|' + '---|' * 9]
    for m in rows:
        lines.append(
            f"| {m['scenario']} | {m['controller']} | {_fmt(m['force_rms_n'])} | "
            f'{_settling_cells(m)} | {_fmt(m["peak_force_n"], digits=1)} | '
            f"{_fmt(m['free_rms_m'], 1000.0, 3)} | {_fmt(m['free_max_m'], 1000.0, 3)} | "
            f"{_fmt(m['v_rms_n'])} | {_fmt(m['final_penetration_m'], 1000.0, 3)} |")
    return '\n'.join(lines)


def _variant(scenario: Scenario, init: str, training: str) -> Scenario:
    ctrl = scenario.controller
    network = dataclasses.replace(ctrl.network, init=init)
    return dataclasses.replace(
        scenario, controller=dataclasses.replace(ctrl, kind='neural', network=network,
                                                 training_signal=training))


def variants_table() -> tuple[str, list[dict[str, Any]]]:
    lines = ['| scenario | init | training signal | force RMS settled [N] | '
             'settling per event [s] | free-axis RMS [mm] | RMS v [N] |', '|' + '---|' * 7]
    rows = []
    for name in ('wall_step_robust', 'tilted_circle_robust', 'sine_surface_robust'):
        base = build_scenario(scenario_parameters(name))
        for init in ('zero', 'random'):
            for training in ('consistent', 'printed'):
                m = simulate(_variant(base, init, training)).metrics()
                m.update(init=init, training=training)
                rows.append(m)
                lines.append(
                    f"| {name} | {init} | {training} | {_fmt(m['force_rms_n'])} | "
                    f"{_settling_cells(m)} | {_fmt(m['free_rms_m'], 1000.0, 3)} | "
                    f"{_fmt(m['v_rms_n'])} |")
    return '\n'.join(lines), rows


FACTORS = (0.8, 1.0, 1.2, 1.5, 2.0, 3.0, 4.0, 8.0)


def _envelope_ratio(scenario: Scenario, factor: float) -> str:
    """Peak |F_d - F_e| over [3, 4) s over that over [1, 2) s (bilateral spring).

    Marked with '*' when the torques hit their limits (the oscillation has saturated).
    """
    ke = factor * scenario.controller.gains.routh_limit_n_per_m()
    env = ContactEnvironment(scenario.environment.surface, StiffnessProfile((ke,)),
                             unilateral=False)
    r = simulate(dataclasses.replace(scenario, environment=env), 'classical')
    err = np.abs(r.f_d[:, 0] - r.f_e[:, 0])
    early = err[(r.t >= 1.0) & (r.t < 2.0)].max()
    late = err[(r.t >= 3.0) & (r.t < 4.0)].max()
    return f'{late / early:.3g}' + ('*' if r.saturations else '')


def stability_table() -> str:
    """Growth of the force oscillation past the Routh limit, per sampling period."""
    lines = ['| k_e / Routh limit | ' + ' | '.join(f'{f:g}' for f in FACTORS) + ' |',
             '|---|' + '---|' * len(FACTORS)]
    for te in (0.005, 0.001):
        params = scenario_parameters('wall_step')
        params['trajectory'].update({'force.magnitude_n': 5.0, 'force.direction': 'fixed',
                                     'path.step_offsets_m': [0.0, 0.0, 0.0]})
        for node in params.values():
            node['duration_s'] = 4.0
            node['control_period_s'] = te
        params['plant']['plant_step_s'] = te / 5.0
        base = build_scenario(params)
        cells = [_envelope_ratio(base, f) for f in FACTORS]
        lines.append(f'| T_e = {1000 * te:g} ms | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--out', type=Path, default=Path('docs'))
    p.add_argument('--skip-stability', action='store_true')
    args = p.parse_args()
    results_dir = args.out / 'results'
    results_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in [s for s in PAPER if s in list_scenarios()]:
        scenario = build_scenario(scenario_parameters(name))
        runs = [simulate(scenario, kind) for kind in ('classical', 'neural')]
        plot_results(runs, args.out / 'figures')
        rows += [r.metrics() for r in runs]
        print(f'{name}: done', file=sys.stderr)
    (results_dir / 'metrics.json').write_text(json.dumps(rows, indent=2))
    (results_dir / 'metrics.md').write_text(metrics_table(rows) + '\n')
    table, variant_rows = variants_table()
    (results_dir / 'variants.md').write_text(table + '\n')
    (results_dir / 'variants.json').write_text(json.dumps(variant_rows, indent=2))
    print(metrics_table(rows))
    print()
    print(table)
    if not args.skip_stability:
        stability = stability_table()
        (results_dir / 'stability.md').write_text(stability + '\n')
        print()
        print(stability)
    return 0


if __name__ == '__main__':
    sys.exit(main())
