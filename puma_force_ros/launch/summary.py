"""The end of a run: the summary (metrics, timings, node outcomes) printed and as JSON.

``--summary-json`` is strict JSON (`puma_force_ros.strict_json`): a value that is not a
number (e.g. the real-time factor of a run that never ticked) is written as null, never as
a ``NaN`` literal.
"""

from __future__ import annotations

import math
import time
from typing import Any

from puma_force_ros.strict_json import dumps

__all__ = ['report_run']


def report_run(run: Any, exit_code: int) -> None:
    """Print the run's metrics and timings; write ``--summary-json`` when asked.

    Parameters
    ----------
    run : Launcher
        The finished run (`puma_force_ros.launch.run.Launcher`).
    exit_code : int
        The launcher's exit status.
    """
    run.sink.clear_status()
    wall = getattr(run, 't_end', time.monotonic()) - run.t_start
    metrics = run.monitor.metrics() if run.monitor is not None else None
    summary: dict[str, Any] = {
        'run': run.metadata,
        'scenario': run.scenario_name, 'controller': run.kind, 'mode': run.mode,
        'duration_s': run.scenario.duration_s,
        'control_period_s': run.scenario.control_period_s,
        'complete': run.complete, 'failure': run.failure, 'exit_code': exit_code,
        'wall_s': wall, 'nodes': getattr(run, 'outcomes', {}),
        'pids': {n: c.pid for n, c in run.children.items()},
        'restarts': {n: c.restarts for n, c in run.children.items()},
        'final_lines': dict(run.final_lines), 'metrics': metrics,
        'mcap': str(run.mcap_path) if run.mcap_path is not None else None,
    }
    if run.monitor is not None:
        m = run.monitor
        summary['diagnostics'] = m.diagnostics
        summary['ticks_observed_per_signal'] = {
            name: int(m.seen[:, col].sum()) for name, col in m._column.items()}
        summary['real_time_factor'] = m.real_time_factor()
        if m.first_clock_wall is not None and m.last_clock_wall is not None:
            summary['ticking_wall_s'] = m.last_clock_wall - m.first_clock_wall
            summary['ticks_seen_on_clock'] = int(round(
                (m.sim_time_s - m.first_clock_sim) / run.scenario.control_period_s)) + 1
    if 'matched' in run.plant_times:
        summary['startup_s'] = run.plant_times['matched'] - run.t_start
    if {'matched', 'complete'} <= set(run.plant_times):
        # The plant's own wall time from tick 0 to its last tick (its 'complete' status),
        # else the launcher's from the two status messages.
        run_s = run.plant_run_wall_s
        if run_s is None:
            run_s = run.plant_times['complete'] - run.plant_times['matched']
        ticks = run.scenario.ticks
        summary['plant_run_wall_s'] = run_s
        summary['ticks_per_s'] = ticks / run_s if run_s > 0 else math.nan
    summary['plant_report'] = run.plant_report
    for name, how in summary['nodes'].items():
        if 'SIGTERM' in how or 'SIGKILL' in how:
            run.sink.info(f'warning: {name} did not stop on SIGINT ({how})')
    if metrics is not None:
        from puma_force_ros.simulate import format_metrics_table

        print(format_metrics_table([metrics]), flush=True)
        if metrics['ticks_observed'] < metrics['ticks_expected']:
            run.sink.info(f"metrics over {metrics['ticks_observed']} of "
                           f"{metrics['ticks_expected']} ticks (the others were not "
                           'observed completely)')
    elif run.monitor is not None:
        run.sink.info('no metrics: fewer than two complete ticks were observed')
    if run.plant_report:
        run.sink.info(f'plant: {run.plant_report}')
    timing = f'wall time {wall:.2f} s'
    if 'startup_s' in summary:
        timing += f" (graph matched after {summary['startup_s']:.2f} s)"
    if 'ticks_per_s' in summary:
        rtf = run.scenario.control_period_s * summary['ticks_per_s']
        timing += (f", {summary['ticks_per_s']:.0f} control cycles/s, real-time factor "
                   f'{rtf:.2f}x')
    run.sink.info(timing)
    if run.mcap_path is not None:
        logs = [run.mcap_path, *run.extra_logs]
        for path in logs:
            fresh = path.exists() and path.stat().st_mtime >= run.wall_start - 1.0
            state = 'written' if fresh else ('not written (older file)' if path.exists()
                                             else 'missing')
            run.sink.info(f'recording {state}: {path}')
    if run.args.summary_json is not None:
        run.args.summary_json.parent.mkdir(parents=True, exist_ok=True)
        run.args.summary_json.write_text(dumps(summary, indent=2) + '\n')
