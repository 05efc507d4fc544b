"""Metrics and figures of recorded runs (graph recordings and offline logs alike).

    python -m puma_force_ros.report runs/wall_step.mcap
    python -m puma_force_ros.report run.mcap --out figures/ --json
    python -m puma_force_ros.report --compare classical.mcap neural.mcap --out figures/

The run is rebuilt with `puma_force_ros.io.offline.read_run` (the scenario from the log's
``parameters`` metadata, the signals from its topics) and scored with
`puma_force_ros.core.metrics.compute_metrics`, so a graph recording and the offline log of
the same scenario give the same report. ``--out DIR`` draws the figures of
`puma_force_ros.plots.plot_results` into DIR.

A log cut short by a crash is reported up to its last complete chunk, with one ``warning:``
line on stderr saying so. A missing, empty, corrupt or foreign file, or an MCAP file without
the metadata of a puma_force_ros run, gives one ``error:`` line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import os
from pathlib import Path
import sys
from typing import Any
import warnings

from puma_force_ros import graph
from puma_force_ros.core.metrics import compute_metrics
from puma_force_ros.core.simulator import SimulationResult
from puma_force_ros.errors import LogFileError, PumaForceError
from puma_force_ros.simulate import format_metrics_table
from puma_force_ros.strict_json import dumps

__all__ = ['load_run', 'main', 'report_metrics']

#: Signals `compute_metrics` needs, and the topics they come from (carried or derived).
_NEEDED = {name: graph.carrier(name).full_name
           for name in ('f_e', 'f_d', 'x_d', 'x', 'v', 'normal')}


def load_run(path: str | os.PathLike[str]) -> tuple[SimulationResult, list[str]]:
    """Read a run log; return the run and the warnings met (one sentence each).

    Raises
    ------
    PumaForceError
        If the log is unreadable, holds no run metadata, or lacks a topic the metrics need.
    """
    from puma_force_ros.io.offline import read_run

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        try:
            result = read_run(path)
        except (OSError, RuntimeError, TypeError) as exc:
            # e.g. CDR bytes damaged inside an intact chunk
            raise LogFileError(f'Log {path} is corrupt: {exc}.') from exc
    notes = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    missing = sorted({topic for name, topic in _NEEDED.items() if name not in result.signals})
    if missing:
        raise LogFileError(
            f'Log {path} lacks the topic(s) {missing} the metrics need (recorded with a '
            'topic filter?).'
        )
    if notes:
        ticks = len(result.t)
        end = float(result.t[-1]) if ticks else 0.0
        notes = [
            f'{note.rstrip(".")}; the report covers the {ticks} complete ticks it holds '
            f'(t = 0 to {end:.3f} s of {result.scenario.duration_s:g} s).'
            for note in notes
        ]
    return result, notes


def report_metrics(result: SimulationResult, path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metrics of a run read from ``path``, with the log's name and tick count."""
    metrics = compute_metrics(result)
    metrics['log'] = os.fspath(path)
    metrics['ticks'] = len(result.t)
    return metrics


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='python -m puma_force_ros.report',
        description='Metrics and figures of recorded runs (MCAP files or rosbag2 directories).',
    )
    p.add_argument('file', nargs='?', help='the run log')
    p.add_argument('--compare', nargs=2, metavar=('A', 'B'),
                   help='report two runs side by side')
    p.add_argument('--out', metavar='DIR', type=Path, default=None,
                   help='write the figures (PNG) to DIR')
    p.add_argument('--json', action='store_true', help='print the metrics as JSON')
    p.add_argument('--view', metavar='DIR', type=Path, default=None,
                   help='draw 3D snapshots of the run from its markers into DIR '
                   '(--times T1,T2,..; --gif for an animation; see puma_force_ros.view)')
    p.add_argument('--times', default=None,
                   help='with --view: snapshot times [s], e.g. 0,2,4 (default: start, middle, '
                   'end)')
    p.add_argument('--gif', action='store_true', help='with --view: also an animated GIF')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    if (args.file is None) == (args.compare is None):
        parser.error('give one log FILE or --compare A B')
    paths = [args.file] if args.compare is None else list(args.compare)
    results: list[SimulationResult] = []
    metrics: list[dict[str, Any]] = []
    try:
        for path in paths:
            result, notes = load_run(path)
            for note in notes:
                print(f'warning: {note}', file=sys.stderr)
            results.append(result)
            metrics.append(report_metrics(result, path))
    except PumaForceError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(dumps(metrics if args.compare else metrics[0], indent=2))
    else:

        print(format_metrics_table(metrics))
    if args.view is not None:
        from puma_force_ros.view import parse_times, view

        try:
            times = parse_times(args.times) if args.times is not None else None
            for written in view(paths, args.view, times, args.gif):
                print(f'wrote {written}', file=sys.stderr)
        except PumaForceError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
    if args.out is not None:
        try:
            from puma_force_ros.plots import plot_results
        except ImportError as exc:
            print(f'warning: no figures drawn: puma_force_ros.plots is unavailable ({exc}).',
                  file=sys.stderr)
            return 0
        for written in plot_results(results, args.out):
            print(f'wrote {written}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
