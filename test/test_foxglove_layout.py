"""The shipped Foxglove layout (foxglove/capsule.json): valid, installed, and naming only real topics."""
from __future__ import annotations

import json
import os
import re
import runpy
from pathlib import Path

import pytest
import setuptools

from capsule_ros.sim.contract import IMPACTS, MARKERS, STATE, STATE_NAMES, TOPIC_TYPES, WORLD_FRAME

REPO = Path(__file__).resolve().parent.parent
LAYOUT = REPO / 'foxglove' / 'capsule.json'


@pytest.fixture(scope='module')
def layout() -> dict:
    return json.loads(LAYOUT.read_text())


def named_topics(layout: dict) -> set[str]:
    """Every topic a panel reads: 3D topic settings, plot/state-transition series, table/raw paths.

    A message path is ``/topic.field...`` (ROS names have no dots).  The 3D panel's ``publish``
    settings are what Foxglove would publish on a click, not topics it reads.
    """
    paths = []
    for key, cfg in layout['configById'].items():
        kind = key.split('!')[0]
        if kind == '3D':
            paths += list(cfg.get('topics', {}))
        elif kind in ('Plot', 'StateTransitions'):
            paths += [s['value'] for s in cfg['paths']]
        elif kind in ('Table', 'RawMessages'):
            paths.append(cfg['topicPath'])
        else:
            raise AssertionError(f'panel {key}: teach this test where it names topics')
    return {p.split('.', 1)[0] for p in paths}


def _panels(node):
    """Panel ids of the mosaic tree."""
    if isinstance(node, str):
        yield node
    else:
        assert set(node) >= {'first', 'second', 'direction'}
        yield from _panels(node['first'])
        yield from _panels(node['second'])


def test_layout_is_an_exported_foxglove_layout(layout):
    assert set(layout) >= {'configById', 'layout', 'globalVariables', 'userNodes', 'playbackConfig'}
    panels = list(_panels(layout['layout']))
    assert sorted(panels) == sorted(layout['configById']), 'every panel is placed exactly once'
    kinds = {p.split('!')[0] for p in panels}
    assert {'3D', 'Plot', 'Table'} <= kinds


def test_every_topic_named_is_one_the_nodes_publish(layout):
    published = {'/' + t.lstrip('/') for t in TOPIC_TYPES}
    named = named_topics(layout)
    assert named <= published, f'not published by the nodes: {sorted(named - published)}'
    assert {'/' + MARKERS, '/' + STATE, '/' + IMPACTS} <= named


def test_3d_panel_shows_the_markers_in_the_intestine_frame(layout):
    (cfg,) = [v for k, v in layout['configById'].items() if k.startswith('3D!')]
    assert cfg['followTf'] == WORLD_FRAME
    assert cfg['topics']['/' + MARKERS]['visible'] is True


def test_plots_read_the_named_state_fields(layout):
    want = {'x_c', 'x_m', 'F_e', 'F_x', 'gamma'}
    seen = set()
    for key, cfg in layout['configById'].items():
        if not key.startswith('Plot!'):
            continue
        for series in cfg['paths']:
            m = re.fullmatch(r'/capsule/state\.position\[(\d+)\]', series['value'])
            assert m, series['value']
            name = STATE_NAMES[int(m.group(1))]
            assert series['label'] == name, f'{series["value"]} is {name}, labelled {series["label"]}'
            seen.add(name)
    assert seen == want


def test_setup_installs_the_layout_under_share():
    captured = {}
    real, cwd = setuptools.setup, Path.cwd()
    setuptools.setup = lambda **kw: captured.update(kw)
    os.chdir(REPO)
    try:
        runpy.run_path(str(REPO / 'setup.py'))
    finally:
        setuptools.setup = real
        os.chdir(cwd)
    files = dict(captured['data_files'])
    assert 'foxglove/capsule.json' in files['share/capsule_ros/foxglove']
