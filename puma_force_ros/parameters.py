"""The parameter schema of every node, and loading of the YAML parameter files in config/.

One table per node lists each parameter's name, default, description, range and whether it
is read-only; the nodes declare exactly these (with ``ParameterDescriptor``), and the offline
simulator reads the same files through the same table, so one scenario file drives both.

Files are ROS 2 parameter files keyed by node name (``node: ros__parameters: {...}``, keys
shared by every node under ``/**``). ``config/defaults.yaml`` holds every default;
``config/scenarios/<name>.yaml`` overlays a scenario. Nested mappings are flattened with dots,
as rcl does (``gains: {kp: 1.0}`` is the parameter ``gains.kp``).

This module is ROS-free: it never imports rclpy.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any

import yaml

from puma_force_ros.errors import ConfigurationError, ScenarioNotFoundError

__all__ = [
    'NODE_NAMES',
    'SCHEMA',
    'SHARED',
    'ParameterSpec',
    'config_dir',
    'flatten',
    'list_scenarios',
    'load_parameter_files',
    'resolve_scenario_file',
    'scenario_parameters',
    'validate_node_parameters',
]

SHARED = '/**'
NODE_NAMES = ('plant', 'ft_sensor', 'trajectory', 'controller', 'recorder')


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter.

    Attributes
    ----------
    name : str
        Dotted parameter name.
    default : bool, int, float, str or list
        Default value; its type is the parameter's type (lists of floats are double arrays,
        lists of str are string arrays).
    description : str
        What it is, with units.
    low, high : float or None
        Inclusive range of a scalar number.
    read_only : bool
        True when it fixes structure and cannot change while the node runs.
    length : int or None
        Required length of an array (None: any length).
    choices : tuple of str or None
        Allowed values of a string.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = True
    length: int | None = None
    choices: tuple[str, ...] | None = None

    @property
    def kind(self) -> str:
        """One of 'bool', 'int', 'float', 'str', 'float_array', 'str_array'."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        if isinstance(d, list) and d and all(isinstance(x, str) for x in d):
            return 'str_array'
        return 'float_array'

    def check(self, value: Any, node: str) -> Any:
        """Return ``value`` coerced to this parameter's type, or raise a clear error."""
        where = f'parameter {node}.{self.name}'
        kind = self.kind
        if kind == 'bool':
            if not isinstance(value, bool):
                raise ConfigurationError(f'{where} must be true or false, got {value!r}.')
            return value
        if kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigurationError(f'{where} must be an integer, got {value!r}.')
            self._check_range(float(value), where)
            return value
        if kind == 'float':
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigurationError(f'{where} must be a number, got {value!r}.')
            value = float(value)
            if not math.isfinite(value) and not (self.high == math.inf and value == math.inf):
                raise ConfigurationError(f'{where} must be finite, got {value!r}.')
            self._check_range(value, where)
            return value
        if kind == 'str':
            if not isinstance(value, str):
                raise ConfigurationError(f'{where} must be a string, got {value!r}.')
            if self.choices is not None and value not in self.choices:
                raise ConfigurationError(
                    f'{where} must be one of {list(self.choices)}, got {value!r}.'
                )
            return value
        if not isinstance(value, (list, tuple)):
            raise ConfigurationError(f'{where} must be a list, got {value!r}.')
        if kind == 'str_array':
            if not all(isinstance(x, str) for x in value):
                raise ConfigurationError(f'{where} must be a list of strings, got {value!r}.')
            return list(value)
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            raise ConfigurationError(f'{where} must be a list of numbers, got {value!r}.')
        out = [float(x) for x in value]
        if not all(math.isfinite(x) for x in out):
            raise ConfigurationError(f'{where} must hold finite numbers, got {value!r}.')
        if self.length is not None and len(out) != self.length:
            raise ConfigurationError(
                f'{where} must hold {self.length} numbers, got {len(out)}: {value!r}.'
            )
        return out

    def _check_range(self, value: float, where: str) -> None:
        low = -math.inf if self.low is None else self.low
        high = math.inf if self.high is None else self.high
        if not low <= value <= high:
            raise ConfigurationError(
                f'{where} = {value!r} is out of range; accepted: [{low:g}, {high:g}].'
            )


def _p(name: str, default: Any, description: str, **kw: Any) -> ParameterSpec:
    return ParameterSpec(name, default, description, **kw)


# Parameters every node reads, set once under /** in the files.
_SHARED_SPECS = (
    _p('scenario_name', 'custom', 'Name of the scenario this run executes.'),
    _p('control_period_s', 0.005, 'Control period T_e [s].', low=1e-4, high=0.1),
    _p('duration_s', 8.0, 'Length of the run in simulated time [s].', low=0.0, high=1e6),
    _p('environment.surface', 'plane', 'Surface geometry.', choices=('plane', 'sine')),
    _p('environment.plane.point_m', [0.45, 0.04, 0.45], 'A point X_e of the plane [m].',
       length=3),
    _p('environment.plane.normal', [1.0, 0.0, 0.0],
       'Normal of the plane pointing into the environment [1].', length=3),
    _p('environment.sine.x_es_m', 0.2, 'Mean x of the sine surface [m].'),
    _p('environment.sine.amplitude_m', 0.03, 'Amplitude dz of the sine surface [m].'),
    _p('environment.sine.period_m', 0.3, 'Period l of the sine surface along z [m].',
       low=1e-6),
    _p('environment.sine.z_es_m', 0.0, 'Shift z_es of the sine surface along z [m].'),
    _p('environment.stiffness_n_per_m', [1.0e4],
       'Stiffness k_e of each interval [N/m] (the true environment; the controller uses '
       'the largest for its stability check).'),
    _p('environment.switch_times_s', [0.0], 'Start time of each stiffness interval [s].'),
    _p('metrics.force_band_n', 0.5, 'Half-width of the settling band on the force [N].',
       low=0.0),
    _p('metrics.settle_window_s', 0.5,
       'Window after each event excluded from the steady-state force RMS [s].', low=0.0),
    _p('metrics.free_axis', [0.0, 1.0, 0.0],
       'Direction of free motion for the position-error metrics [1].', length=3),
)

_PLANT_SPECS = (
    _p('mode', 'lockstep', 'Clock mode.', choices=('lockstep', 'realtime')),
    _p('plant_step_s', 0.001, 'Integration step h of the plant [s].', low=1e-6, high=0.1),
    _p('integrator', 'rk4', 'Fixed-step integrator.', choices=('rk4', 'semi_implicit_euler')),
    _p('tool_mass_kg', 2.0, 'True tool point mass at the wrist centre [kg].', low=0.0,
       high=100.0),
    _p('include_rotor_inertia', True, 'Add the reflected rotor inertias G^2 J_m.'),
    _p('viscous_friction_n_m_s', [0.0, 0.0, 0.0], 'Viscous friction per joint [N m s/rad].',
       length=3),
    _p('coulomb_friction_n_m', [0.0, 0.0, 0.0], 'Coulomb friction per joint [N m].',
       length=3),
    _p('gravity_m_per_s2', 9.81, 'Gravity along -z of the base [m/s^2].', low=0.0, high=100.0),
    _p('torque_limit_n_m', [97.6, 186.4, 89.4],
       'Saturation of each joint torque [N m] (PUMA 560 maxima, Armstrong et al. 1986).',
       length=3),
    _p('initial_position_m', [0.45, 0.04, 0.45],
       'Initial wrist-centre position [m] (the arm starts at rest there).', length=3),
    _p('command_timeout_ticks', 20,
       'Realtime: ticks without a command before the watchdog brakes; lockstep: none.',
       low=1, high=100000),
    _p('wait_for_subscribers', 0,
       'Start: subscribers each of /clock, /joint_states and /contact/wrench must have beyond '
       "the graph's own (e.g. 1 for a recorder).", low=0, high=1000),
    _p('brake_damping_n_m_s', 20.0,
       'Joint damping of the safe holding torque g(q) - d qd used when commands stop '
       '[N m s/rad].', low=0.0, high=1e4),
    _p('lockstep_timeout_s', 10.0,
       'Lockstep: wall time to wait for a command before reporting the controller stalled [s].',
       low=0.01, high=3600.0),
)

_FT_SENSOR_SPECS = (
    _p('bias_n', [0.0, 0.0, 0.0], 'Constant force bias [N].', length=3, read_only=False),
    _p('noise_std_n', 0.0, 'White noise standard deviation per axis [N].', low=0.0,
       high=1e3, read_only=False),
    _p('lowpass_hz', 0.0, 'First-order low-pass cut-off [Hz]; 0 = off.', low=0.0, high=1e4),
    _p('delay_samples', 0, 'Delay in control periods; 0 = none.', low=0, high=1000),
    _p('seed', 0, 'Seed of the noise generator.', low=0, high=2**31 - 1),
)

_TRAJECTORY_SPECS = (
    _p('path.type', 'hold', 'Kind of path.', choices=('hold', 'ellipse', 'surface_sweep')),
    _p('path.point_m', [0.45, 0.04, 0.45], 'hold: the held point [m].', length=3),
    _p('path.step_times_s', [0.0], 'hold: times of the position steps [s] (empty: none).'),
    _p('path.step_offsets_m', [0.0, 0.0, 0.0],
       'hold: offsets of the steps, 3 numbers per step [m].'),
    _p('path.center_m', [0.424, 0.3, 0.0], 'ellipse: centre c [m].', length=3),
    _p('path.cos_amplitude_m', [0.106, 0.0, 0.1], 'ellipse: cosine amplitude a [m].',
       length=3),
    _p('path.sin_amplitude_m', [0.0, 0.15, 0.0], 'ellipse: sine amplitude b [m].', length=3),
    _p('path.period_s', 8.0, 'ellipse: period T [s].', low=1e-3),
    _p('path.ramp_s', 0.0,
       'ellipse: the angular speed ramps smoothly from 0 over this time [s] (0: the paper, '
       'full speed at t = 0 while the arm starts at rest).', low=0.0),
    _p('path.start_m', [0.175, 0.3, 0.2], 'surface_sweep: start point A (y, z used) [m].',
       length=3),
    _p('path.end_z_m', 0.5, 'surface_sweep: z of the end point B [m].'),
    _p('path.speed_m_per_s', 0.05, 'surface_sweep: rate of z [m/s].', low=1e-6),
    _p('path.offset_m', 0.0, 'surface_sweep: planned depth into the surface along x [m].'),
    _p('force.magnitude_n', 0.0, 'Magnitude of F_d [N].', low=0.0, high=1e4),
    _p('force.direction', 'surface_normal', 'Direction of F_d.',
       choices=('surface_normal', 'fixed')),
    _p('force.fixed_direction', [1.0, 0.0, 0.0], 'Direction of F_d when fixed [1].', length=3),
)

_CONTROLLER_SPECS = (
    _p('kind', 'neural', 'Control law: classical (eq. 9) or neural (eq. 31).',
       choices=('classical', 'neural')),
    _p('gains.md', 1.0, 'Desired inertia m_d [kg].', low=1e-9, high=1e6, read_only=False),
    _p('gains.kv', 60.0, 'Velocity gain k_v [N s/m].', low=1e-9, high=1e7, read_only=False),
    _p('gains.kp', 1200.0, 'Position gain k_p [N/m].', low=1e-9, high=1e9, read_only=False),
    _p('gains.ki', 8000.0 / (1200.0 * 1.0e4), 'Force integral gain k_i [m/(N s)].',
       low=1e-12, high=1.0, read_only=False),
    _p('force_feedforward', 'auto',
       'Feed the measured force forward: auto = on for classical, off for neural.',
       choices=('auto', 'on', 'off')),
    _p('training_signal', 'consistent', 'Form of v: K_p (X_c - X) or the printed K_p E_p.',
       choices=('consistent', 'printed')),
    _p('accel_filter_hz', 0.0, 'Low-pass on the acceleration estimate [Hz]; 0 = off.',
       low=0.0, high=1e4),
    _p('model.tool_mass_kg', 2.0, 'Tool mass the controller believes in [kg].', low=0.0,
       high=100.0),
    _p('model.include_rotor_inertia', True, 'Nominal model includes rotor inertia.'),
    _p('network.hidden_units', 6, 'Hidden units n_H.', low=1, high=1000),
    _p('network.learning_rate', 8.0e-4, 'Learning rate eta.', low=0.0, high=10.0,
       read_only=False),
    _p('network.momentum', 0.9, 'Momentum mu.', low=0.0, high=0.999999, read_only=False),
    _p('network.init', 'random',
       "Initial weights: random (seeded, the paper's Remark 4) or zero (its algorithm; only "
       'the output biases can then learn).', choices=('zero', 'random')),
    _p('network.init_scale', 0.1, 'Standard deviation of random initial weights.', low=0.0,
       high=10.0),
    _p('network.seed', 0, 'Seed of the random initial weights.', low=0, high=2**31 - 1),
    _p('network.input_scale', [1.0, 1.0, 1.0, 0.1],
       'Multipliers of the inputs X_c [1/m], Xdot_d [s/m], Xddot_d [s^2/m], F_e [1/N].',
       length=4),
    _p('network.output_limit', 200.0, 'Bound on each component of phi [N].', low=1e-9,
       high=1e6),
    _p('stale_ticks', 20,
       'Ticks an input may be missing before the controller stops commanding (the plant then '
       'holds its last torque, then brakes).', low=1,
       high=100000),
)

_RECORDER_SPECS = (
    _p('output_path', '', 'MCAP file to write (empty: runs/<timestamp>_<scenario>.mcap).'),
    _p('topics', ['.*'], 'Regular expressions of the topics to record.'),
    _p('compression', 'zstd', 'Chunk compression.', choices=('zstd', 'lz4', 'none')),
    _p('flush_period_s', 1.0, 'Wall time between flushes [s].', low=0.01, high=3600.0),
    _p('discovery_period_s', 0.5, 'Wall time between topic discoveries [s].', low=0.01,
       high=3600.0),
    _p('run_metadata_json', '',
       'JSON object {node: {parameter: value}} of every node of the run, stored in the log '
       '(the launcher fills it; without it a log cannot be turned back into a scenario).'),
)

SCHEMA: dict[str, tuple[ParameterSpec, ...]] = {
    SHARED: _SHARED_SPECS,
    'plant': _PLANT_SPECS,
    'ft_sensor': _FT_SENSOR_SPECS,
    'trajectory': _TRAJECTORY_SPECS,
    'controller': _CONTROLLER_SPECS,
    'recorder': _RECORDER_SPECS,
}


def node_specs(node: str) -> tuple[ParameterSpec, ...]:
    """Every parameter ``node`` declares: the shared ones, then its own."""
    if node not in SCHEMA or node == SHARED:
        raise ConfigurationError(f'unknown node {node!r}; known nodes: {list(NODE_NAMES)}.')
    return _SHARED_SPECS + SCHEMA[node]


def config_dir() -> Path:
    """The folder holding defaults.yaml and scenarios/.

    The source tree's config/ when run from a checkout, else the installed
    ``share/puma_force_ros/config``.
    """
    here = Path(__file__).resolve().parent.parent / 'config'
    if (here / 'defaults.yaml').is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory('puma_force_ros')) / 'config'
    except Exception:  # noqa: BLE001 - any failure means "not installed that way"
        import sys

        return Path(sys.prefix) / 'share' / 'puma_force_ros' / 'config'


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped in config/scenarios/."""
    return sorted(p.stem for p in (config_dir() / 'scenarios').glob('*.yaml'))


def resolve_scenario_file(name_or_path: str) -> Path:
    """The file of a shipped scenario name, or a user's path to a scenario file."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.is_file():
        if not path.is_file():
            raise ScenarioNotFoundError(f'scenario file {str(path)!r} does not exist.')
        return path
    candidate = config_dir() / 'scenarios' / f'{name_or_path}.yaml'
    if not candidate.is_file():
        raise ScenarioNotFoundError(
            f'unknown scenario {name_or_path!r}; known scenarios: {list_scenarios()} '
            '(or give the path of a .yaml file).'
        )
    return candidate


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten nested mappings into dotted keys, as rcl does for parameter files."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, f'{name}.'))
        else:
            out[name] = value
    return out


def _read_parameter_file(path: Path) -> dict[str, dict[str, Any]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigurationError(f'cannot read parameter file {str(path)!r}: {exc}.') from exc
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        detail = ' '.join(str(exc).split())
        raise ConfigurationError(
            f'parameter file {str(path)!r} is not valid YAML: {detail}.'
        ) from exc
    if not isinstance(data, Mapping):
        raise ConfigurationError(
            f'parameter file {str(path)!r} must map node names to ros__parameters.'
        )
    out: dict[str, dict[str, Any]] = {}
    for node, section in data.items():
        node_name = str(node).lstrip('/') if node != SHARED else SHARED
        if node_name != SHARED and node_name not in SCHEMA:
            raise ConfigurationError(
                f'parameter file {str(path)!r} names unknown node {node!r}; known nodes: '
                f'{[SHARED, *NODE_NAMES]}.'
            )
        if not isinstance(section, Mapping) or set(section) != {'ros__parameters'}:
            raise ConfigurationError(
                f'in {str(path)!r}, node {node!r} must hold exactly one key, ros__parameters.'
            )
        params = section['ros__parameters'] or {}
        if not isinstance(params, Mapping):
            raise ConfigurationError(
                f'in {str(path)!r}, {node!r} ros__parameters must be a mapping.'
            )
        out.setdefault(node_name, {}).update(flatten(params))
    return out


def load_parameter_files(paths: Iterable[Path]) -> dict[str, dict[str, Any]]:
    """Merge parameter files (later ones win) into {node: {param: value}}, validated.

    Every key must be a declared parameter of its node (shared keys of every node), with a
    value of the right type and range; the result holds every node's full parameter set.
    """
    merged: dict[str, dict[str, Any]] = {SHARED: {}}
    for path in paths:
        for node, params in _read_parameter_file(Path(path)).items():
            merged.setdefault(node, {}).update(params)
    result: dict[str, dict[str, Any]] = {}
    shared = merged.get(SHARED, {})
    for node in NODE_NAMES:
        values = {**shared, **merged.get(node, {})}
        result[node] = validate_node_parameters(node, values)
    return result


def validate_node_parameters(node: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults overlaid with ``values`` for ``node``; unknown names and bad values refused."""
    specs = {s.name: s for s in node_specs(node)}
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise ConfigurationError(
            f'node {node!r} has no parameter(s) {unknown}; check the spelling against '
            f'config/defaults.yaml.'
        )
    out = {name: spec.default for name, spec in specs.items()}
    for name, value in values.items():
        out[name] = specs[name].check(value, node)
    return out


def scenario_files(name_or_path: str) -> list[Path]:
    """The parameter files of a scenario: defaults.yaml then the scenario overlay."""
    return [config_dir() / 'defaults.yaml', resolve_scenario_file(name_or_path)]


def scenario_parameters(name_or_path: str) -> dict[str, dict[str, Any]]:
    """Every node's validated parameters for a scenario name or file."""
    return load_parameter_files(scenario_files(name_or_path))

