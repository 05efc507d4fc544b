"""Layering: no module of puma_force_ros.core may import rclpy, directly or indirectly."""

from __future__ import annotations

import importlib.util
import json
import os
import pkgutil
import subprocess
import sys

import pytest

_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _core_modules() -> list[str]:
    """Find every module under puma_force_ros/core by walking the package directory."""
    core_dir = os.path.join(_REPO, 'puma_force_ros', 'core')
    if not os.path.isdir(core_dir):
        return []
    names = ['puma_force_ros.core']
    for info in pkgutil.walk_packages([core_dir], prefix='puma_force_ros.core.'):
        names.append(info.name)
    return sorted(names)


_PROBE = """
import importlib, json, sys
name = sys.argv[1]
importlib.import_module(name)
print(json.dumps(sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))))
"""


def test_core_package_is_discovered() -> None:
    """The walk finds something once core/ exists, so the check below is not vacuous."""
    spec = importlib.util.find_spec('puma_force_ros')
    if spec is None or not os.path.isdir(os.path.join(_REPO, 'puma_force_ros', 'core')):
        pytest.fail('puma_force_ros/core is missing: the layering check has nothing to check.')
    assert _core_modules()


@pytest.mark.parametrize('module', _core_modules())
def test_core_module_does_not_import_rclpy(module: str) -> None:
    """Import one core module in a fresh interpreter and list the rclpy modules it loaded."""
    result = subprocess.run(
        [sys.executable, '-c', _PROBE, module],
        cwd=_REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, f'importing {module} failed:\n{result.stderr}'
    loaded = json.loads(result.stdout.strip().splitlines()[-1])
    assert loaded == [], f'{module} imports rclpy (loaded: {", ".join(loaded)}).'
