# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
One spec per node drives declaration and validation; the YAML and the README follow it.

The specs are read from the node modules; the YAML is read back with a YAML parser and the
README table as text, so a parameter added, renamed or given another default in one place and
not the others fails here.
"""

from pathlib import Path
import re

import pytest

rclpy = pytest.importorskip('rclpy')

from rcl_interfaces.msg import ParameterType  # noqa: E402, I100 -- after importorskip
from rclpy.parameter import Parameter as RosParameter  # noqa: E402
from ua2mdc_ros.ros.parameters import declare_parameters, FromCheckpoint, Parameter  # noqa: E402
from ua2mdc_ros.tools import parameter_docs  # noqa: E402
import yaml  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def specs():
    return parameter_docs.node_specs()


@pytest.fixture
def node():
    rclpy.init()
    node = rclpy.create_node('spec_probe')
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def test_lander_yaml_sets_every_parameter_at_its_default(specs):
    assert (ROOT / 'config' / 'lander.yaml').read_text() == parameter_docs.lander_yaml(specs), \
        'config/lander.yaml is stale: python -m ua2mdc_ros.tools.parameter_docs --write'
    loaded = yaml.safe_load((ROOT / 'config' / 'lander.yaml').read_text())
    assert set(loaded) == {f'/**/{name}' for name in specs}
    for name, spec in specs.items():
        values = loaded[f'/**/{name}']['ros__parameters']
        expected = {p.name: p.default for p in spec if not isinstance(p.default, FromCheckpoint)}
        assert values == expected, name
        for p in spec:
            if p.name in values:
                p.check(values[p.name] if values[p.name] != [] else None)


def test_the_readme_table_is_the_specs(specs):
    readme = (ROOT / 'README.md').read_text()
    table = readme[readme.index(parameter_docs.TABLE_BEGIN):readme.index(parameter_docs.TABLE_END)]
    rows = [r for r in table.splitlines() if r.startswith('| ') and '---' not in r][1:]
    named = [re.match(r'\| [^|]* \| `(\w+)`', r).group(1) for r in rows]
    assert named == [p.name for spec in specs.values() for p in spec]
    assert parameter_docs.readme_with_tables(readme, specs) == readme, \
        'the README tables are stale: python -m ua2mdc_ros.tools.parameter_docs --write'


def test_names_are_unique_and_defaults_valid(specs):
    for name, spec in specs.items():
        names = [p.name for p in spec]
        assert len(names) == len(set(names)), name
        for p in spec:
            assert p.description, p.name
            if not isinstance(p.default, FromCheckpoint):
                assert p.check(p.default) == p.default, p.name


def test_a_spec_declares_descriptors_and_checks_start_values(node):
    spec = (Parameter('mode', 'deploy', 'a mode', choices=('explore', 'deploy'), runtime=True),
            Parameter('rate_hz', 50.0, 'a rate', 1.0, 1000.0),
            Parameter('episodes', 0, 'a count', 0, 10),
            Parameter('bounds', [-1.0, -1.0], 'bounds'),
            Parameter('alpha', FromCheckpoint(float), 'a level', 0.001, 1.0, runtime=True))
    values = declare_parameters(node, spec, defaults={'alpha': 0.1})
    assert vars(values) == {'mode': 'deploy', 'rate_hz': 50.0, 'episodes': 0,
                            'bounds': [-1.0, -1.0], 'alpha': 0.1}
    described = {d.name: d for d in node.describe_parameters([p.name for p in spec])}
    assert described['mode'].additional_constraints == 'one of: explore, deploy'
    assert not described['mode'].read_only and described['rate_hz'].read_only
    assert described['rate_hz'].floating_point_range[0].to_value == 1000.0
    assert described['episodes'].integer_range[0].to_value == 10
    assert described['bounds'].dynamic_typing
    assert described['alpha'].type == ParameterType.PARAMETER_DOUBLE


def test_start_values_outside_the_spec_are_one_line_errors():
    mode = Parameter('mode', 'deploy', 'a mode', choices=('explore', 'deploy'))
    with pytest.raises(ValueError, match=r'^parameter mode must be one of explore, deploy, '
                                         r"got 'fly'$"):
        mode.check('fly')
    bounds = Parameter('bounds', [-1.0], 'bounds')
    assert bounds.check([0, -2]) == [0.0, -2.0]           # integers, as users type them
    assert bounds.check(None) == []                       # a params file's []
    with pytest.raises(ValueError, match='parameter bounds must be a list of numbers'):
        bounds.check(['a'])
    rate = Parameter('rate_hz', 50.0, 'a rate', 1.0, 1000.0)
    with pytest.raises(ValueError, match=r'parameter rate_hz must be in \[1.0, 1000.0\]'):
        rate.check(0.5)


def test_a_node_declares_exactly_its_spec(node, specs):
    """The monitor's parameters, declared through a real node class, are its spec's."""
    from ua2mdc_ros.nodes.monitor_node import MonitorNode
    monitor = MonitorNode()
    try:
        declared = set(monitor._parameters) - {'use_sim_time', 'start_type_description_service'}
        assert declared == {p.name for p in specs['monitor']}
        monitor.set_parameters([RosParameter('episodes', value=3)])
        # read-only after start, as the spec says
        assert monitor.get_parameter('episodes').value == 0
    finally:
        monitor.destroy_node()


def test_names_that_must_be_absolute_refuse_a_relative_one(specs):
    absolute = [p for spec in specs.values() for p in spec if p.absolute]
    assert {p.name for p in absolute} >= {'weights_topic', 'vehicle_namespaces'}
    for p in absolute:
        relative = ['lander'] if p.kind is list else 'weights'
        with pytest.raises(ValueError, match=f'parameter {p.name} must .*absolute name'):
            p.check(relative)
        assert p.check(p.default) == p.default
