"""Offline closed-loop simulation from the command line.

    python -m puma_force_ros.simulate --scenario tilted_circle_robust --controller neural
    python -m puma_force_ros.simulate --scenario wall_step --compare --plot docs/figures
    python -m puma_force_ros.simulate --scenario wall_step --param controller:gains.kp=2000
    python -m puma_force_ros.simulate --list

Prints a metrics table (or JSON with ``--json``); bad names and files give one error line
and exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
from pathlib import Path
import sys
from typing import Any

from puma_force_ros.core.scenario import (
    Scenario,
    build_scenario,
    check_run_memory,
    check_scenario_stability,
    scenario_warnings,
)
from puma_force_ros.core.simulator import SIGNALS, SimulationResult, simulate
from puma_force_ros.errors import PumaForceError
from puma_force_ros.overrides import apply_overrides
from puma_force_ros.parameters import list_scenarios, scenario_parameters
from puma_force_ros.strict_json import dumps, json_safe

__all__ = ['DEFAULT_SCENARIO', 'format_metrics_table', 'json_safe', 'main', 'run',
           'run_metrics', 'settling_cell']

#: The default job: the in-plane robust circle with designed gains, where the method works.
#: ``--scenario tilted_circle_robust`` is the paper-faithful one.
DEFAULT_SCENARIO = 'tilted_circle_inplane_robust_tuned'

METRIC_ROWS = (
    ('force_rms_n', 'force error RMS, settled [N]', '{:.3f}'),
    ('max_settling_s', 'worst settling time [s]', '{:.3f}'),
    ('peak_force_n', 'peak contact force [N]', '{:.2f}'),
    ('free_rms_m', 'tangent-space error RMS [mm]', 'mm'),
    ('free_max_m', 'tangent-space error max [mm]', 'mm'),
    ('free_axis_rms_m', 'free-axis error RMS [mm]', 'mm'),
    ('contact_lost_s', 'time off the surface [s]', '{:.3f}'),
    ('v_rms_n', 'RMS of v [N]', '{:.3f}'),
    ('final_penetration_m', 'final penetration [mm]', 'mm'),
    ('saturations', 'torque saturations [ticks]', '{}'),
    ('sampled_loop_radius', 'sampled-loop spectral radius', '{:.4f}'),
)


def settling_cell(entry: dict[str, Any]) -> str:
    """'0.150' or 'never (cause)' for one event of ``metrics['settling']``."""
    if entry.get('settling_s') is not None:
        return f"{entry['settling_s']:.3f}"
    cause = entry.get('cause')
    return f'never ({cause})' if cause else 'never'



def _cell(value: Any, fmt: str, none: str = 'n/a') -> str:
    if value is None:
        return none
    if isinstance(value, float) and math.isnan(value):
        return 'n/a'
    if fmt == 'mm':
        return f'{1000.0 * value:.3f}'
    return fmt.format(value)


def format_metrics_table(metrics: Sequence[dict[str, Any]]) -> str:
    """A plain-text table with one column per run."""
    headers = [f"{m['scenario']} / {m['controller']}" for m in metrics]
    rows = [['metric', *headers]]
    for key, label, fmt in METRIC_ROWS:
        if not any(key in m for m in metrics):
            continue  # e.g. the sampled-loop radius of a recorded log
        none = 'never' if key == 'max_settling_s' else 'n/a'
        rows.append([label, *(_cell(m.get(key), fmt, none) for m in metrics)])
    events = max(len(m['settling']) for m in metrics)
    for i in range(events):
        label = 'settling after t = {:.2f} s [s]'.format(metrics[0]['settling'][i]['event_s'])
        rows.append([label, *(settling_cell(m['settling'][i]) for m in metrics)])
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = ['  '.join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def run_metrics(result: SimulationResult) -> dict[str, Any]:
    """The run's metrics plus the sampled-loop verdict of its scenario."""
    m = result.metrics()
    verdict = result.scenario.stability()
    m['sampled_loop_radius'] = verdict.spectral_radius
    m['sampled_loop_margin'] = verdict.margin
    m['effective_routh_limit_n_per_m'] = verdict.effective_routh_limit_n_per_m
    return m


#: Memory the simulator keeps per control tick [bytes]: every signal of the result, float64.
SIMULATION_BYTES_PER_TICK = 8 * sum(math.prod(shape) for shape, _ in SIGNALS.values())


def run(scenario: Scenario, controller: str | None, show_progress: bool) -> SimulationResult:
    """Simulate one scenario (its sampled loop and its memory need checked first), optionally
    with a progress bar."""
    check_run_memory(scenario, SIMULATION_BYTES_PER_TICK, 'the offline simulator')
    check_scenario_stability(scenario if controller is None
                             else scenario.with_controller(controller))
    if not show_progress:
        return simulate(scenario, controller)
    from tqdm import tqdm

    kind = controller or scenario.controller.kind
    with tqdm(total=scenario.ticks, desc=f'{scenario.name}/{kind}', unit='tick',
              file=sys.stderr, leave=False) as bar:
        def progress(k: int, n: int) -> None:
            bar.update(k - bar.n)

        return simulate(scenario, controller, progress)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='python -m puma_force_ros.simulate',
        description='Simulate the PUMA 560 force/position loop offline and print its metrics.',
    )
    p.add_argument('--scenario', default=DEFAULT_SCENARIO,
                   help='scenario name (see --list) or path of a scenario .yaml file '
                        f'(default {DEFAULT_SCENARIO}; the paper-faithful circle is '
                        'tilted_circle_robust)')
    p.add_argument('--param', action='append', default=[], metavar='[NODE:]NAME=VALUE',
                   help='override a parameter (repeatable), e.g. controller:gains.kp=2000; '
                        'without NODE, every node that declares NAME')
    p.add_argument('--controller', choices=('classical', 'neural'), default=None,
                   help="control law (default: the scenario's)")
    p.add_argument('--compare', action='store_true', help='run classical and neural')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p.add_argument('--plot', metavar='DIR', type=Path, default=None,
                   help='write PNG figures of the run(s) to DIR')
    p.add_argument('--mcap', metavar='FILE', type=Path, default=None,
                   help='also write the run as an MCAP log, with its 3D view (robot '
                   'description, TF, markers; single run only)')
    p.add_argument('--list', action='store_true', help='list the shipped scenarios')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    return p


def print_scenarios() -> int:
    """Print the shipped scenario names (``--list`` of simulate and bringup); exit status."""
    try:
        names = list_scenarios()
    except PumaForceError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    for name in names:
        print(name)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = _parser().parse_args(argv)
    if args.list:
        return print_scenarios()
    kinds = ['classical', 'neural'] if args.compare else [args.controller]
    show = not args.no_progress and sys.stderr.isatty()
    try:
        params = apply_overrides(scenario_parameters(args.scenario), args.param)
        scenario = build_scenario(params)
        for note in scenario_warnings(scenario):
            print(f'warning: {note}', file=sys.stderr)
        results = [run(scenario, kind, show) for kind in kinds]
        if args.plot is not None:
            from puma_force_ros.plots import plot_results

            written = plot_results(results, args.plot)
            for path in written:
                print(f'wrote {path}', file=sys.stderr)
        if args.mcap is not None:
            if len(results) != 1:
                raise PumaForceError('--mcap writes one run; drop --compare.')
            from puma_force_ros.io.offline import write_simulation_mcap

            kind = results[0].controller_kind
            logged = {node: {**values, 'kind': kind} if node == 'controller' else values
                      for node, values in params.items()}
            write_simulation_mcap(results[0], args.mcap, parameters=logged, view=True)
            print(f'wrote {args.mcap}', file=sys.stderr)
    except PumaForceError as exc:
        print('error: ' + ' '.join(str(exc).split()), file=sys.stderr)
        return 2
    except MemoryError:
        print('error: the run does not fit in memory; shorten duration_s or lengthen '
              'control_period_s.', file=sys.stderr)
        return 2
    metrics = [run_metrics(r) for r in results]
    if args.json:
        print(dumps(metrics if args.compare else metrics[0], indent=2))
    else:
        print(format_metrics_table(metrics))
    return 0


if __name__ == '__main__':
    sys.exit(main())
