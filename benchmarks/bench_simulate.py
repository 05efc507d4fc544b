"""Real-time factor of the offline simulator: simulated seconds per wall second.

    python benchmarks/bench_simulate.py [--repeats 5] [--integrator rk4 semi_implicit_euler]

Every shipped scenario with both controllers, T_e = 5 ms, 1 ms plant step; median of the
repeats (after one warm-up run). Results go to benchmarks/results/simulate.json.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_common import machine, machine_line, write_result  # noqa: E402

from puma_force_ros.core.scenario import build_scenario  # noqa: E402
from puma_force_ros.core.simulator import simulate  # noqa: E402
from puma_force_ros.parameters import list_scenarios, scenario_parameters  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--repeats', type=int, default=5)
    p.add_argument('--integrator', nargs='+', default=['rk4', 'semi_implicit_euler'])
    args = p.parse_args()
    info = machine()
    print(machine_line(info))
    rows = []
    for name in list_scenarios():
        base = build_scenario(scenario_parameters(name))
        for integrator in args.integrator:
            plant = dataclasses.replace(base.plant, integrator=integrator, step_s=0.001)
            scenario = dataclasses.replace(base, plant=plant)
            for kind in ('classical', 'neural'):
                simulate(scenario, kind)
                times = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    simulate(scenario, kind)
                    times.append(time.perf_counter() - t0)
                wall = statistics.median(times)
                rows.append({'scenario': name, 'integrator': integrator, 'controller': kind,
                             'sim_s': scenario.duration_s, 'wall_s_median': wall,
                             'realtime_factor': scenario.duration_s / wall})
                print(f'{name:30s} {integrator:20s} {kind:9s} {scenario.duration_s:4.1f} s '
                      f'in {1000 * wall:7.1f} ms  ->  {scenario.duration_s / wall:6.1f}x')
    path = write_result('simulate', {'machine': info, 'control_period_s': 0.005,
                                     'plant_step_s': 0.001, 'repeats': args.repeats,
                                     'runs': rows})
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
