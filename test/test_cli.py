"""The capsule-ros command line as a user runs it (a separate process)."""
import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def run(*args, tmp_path):
    env = dict(os.environ, CAPSULE_ROS_CACHE=str(tmp_path / 'cache'), MPLBACKEND='Agg')
    exe = Path(sys.executable).parent / 'capsule-ros'   # the installed console script
    return subprocess.run([str(exe), *args], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=600)


def test_force_curve_csv_and_plot(tmp_path):
    out = run('force-curve', '--config', str(ROOT / 'config' / 'default.yaml'), '--model', 'G',
              '--from', '0.004', '--to', '0.036', '--step', '2e-5', '--csv', 'fc.csv',
              '--plot', 'fc.png', tmp_path=tmp_path)
    assert out.returncode == 0, out.stderr
    with open(tmp_path / 'fc.csv') as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ['x_c', 'F_x', 'F_y', 'M', 'delta_max', 'gamma']
    data = np.array(rows[1:], dtype=float)
    assert data[0, 0] == pytest.approx(0.004) and data[-1, 0] == pytest.approx(0.036)
    assert np.allclose(np.diff(data[:, 0]), 2e-5)
    assert np.allclose(data[:, 2], data[0, 2], rtol=1e-5)        # F_y = G throughout
    assert data[:, 1].min() < -5e-3                             # a resisting force of mN
    assert (tmp_path / 'fc.png').stat().st_size > 10_000
    # the second run comes from the cache and gives the same numbers
    again = run('force-curve', '--from', '0.004', '--to', '0.036', '--step', '2e-5',
                '--csv', 'fc2.csv', tmp_path=tmp_path)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / 'fc2.csv').read_text() == (tmp_path / 'fc.csv').read_text()


def test_simulate_csv_and_plot(tmp_path):
    out = run('simulate', '--amplitude', '0.02', '--frequency', '20', '--duty', '0.3',
              '--duration', '1', '--csv', 'sim.csv', '--plot', 'sim.png', tmp_path=tmp_path)
    assert out.returncode == 0, out.stderr
    with open(tmp_path / 'sim.csv') as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ['t', 'x_c', 'v_c', 'x_m', 'v_m', 'F_e', 'F_i', 'F_x', 'F_f', 'gamma']
    data = np.array(rows[1:], dtype=float)
    assert len(data) == 1001 and data[-1, 0] == pytest.approx(1.0)
    assert set(np.unique(data[:, 5])) <= {0.0, 0.02}
    assert data[-1, 1] > data[0, 1]                       # it moved forward
    assert (tmp_path / 'sim.png').stat().st_size > 10_000


@pytest.mark.parametrize('args,word', [
    (['simulate', '--amplitude', 'nan', '--frequency', '20', '--duty', '0.5', '--duration', '1'], 'finite'),
    (['simulate', '--amplitude', '0.02', '--frequency', '20', '--duty', '1.5', '--duration', '1'], 'duty_cycle'),
    (['force-curve', '--csv', 'x.csv', '--set', 'tissue.thickness=-1'], 'tissue.thickness'),
    (['force-curve', '--csv', 'x.csv', '--config', 'missing.yaml'], 'does not exist'),
])
def test_bad_input_is_refused_with_a_message(tmp_path, args, word):
    out = run(*args, tmp_path=tmp_path)
    assert out.returncode == 2
    assert word in out.stderr
    assert 'Traceback' not in out.stderr
