"""What machine a benchmark ran on (printed and stored with every result)."""

from __future__ import annotations

import os
import platform


def machine_info() -> dict[str, object]:
    """CPU model, core count, Python and OS of this machine."""
    model = platform.processor() or 'unknown'
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    model = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        'cpu': model,
        'cores': os.cpu_count(),
        'python': platform.python_version(),
        'system': f'{platform.system()} {platform.release()}',
    }
