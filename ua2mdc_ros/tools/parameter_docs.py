# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
config/lander.yaml and the README's tables, generated from the nodes' PARAMETERS and the setups.

A test keeps them equal to what this module writes:

    python -m ua2mdc_ros.tools.parameter_docs --write   # config/lander.yaml and the tables
"""

import argparse
from pathlib import Path
import sys
import textwrap
from typing import Dict, Tuple

from ua2mdc_ros.ros.parameters import FromCheckpoint, Parameter

ROOT = Path(__file__).resolve().parents[2]
NODES = ('sim_bridge', 'policy_node', 'trainer_node', 'monitor', 'recorder')
TABLE_BEGIN, TABLE_END = '<!-- parameters: generated -->', '<!-- parameters: end -->'
LAUNCH_BEGIN, LAUNCH_END = '<!-- launch arguments: generated -->', '<!-- launch arguments: end -->'


def node_specs() -> Dict[str, Tuple[Parameter, ...]]:
    """Return every node's spec, by executable name."""
    from ua2mdc_ros.nodes import (monitor_node, policy_node, recorder_node, sim_bridge_node,
                                  trainer_node)
    modules = {'sim_bridge': sim_bridge_node, 'policy_node': policy_node,
               'trainer_node': trainer_node, 'monitor': monitor_node, 'recorder': recorder_node}
    return {name: modules[name].PARAMETERS for name in NODES}


def yaml_value(p: Parameter) -> str:
    if isinstance(p.default, bool):
        return str(p.default).lower()
    if isinstance(p.default, str):
        return f'"{p.default}"' if p.default == '' or p.default == 'none' else p.default
    if isinstance(p.default, list):
        return '[' + ', '.join(f'"{v}"' if isinstance(v, str) else repr(v)
                               for v in p.default) + ']'
    return repr(p.default)


def lander_yaml(specs) -> str:
    """Return config/lander.yaml: every parameter at its default, described."""
    lines = ['# Parameters of the lander setup: `--ros-args --params-file '
             '<share>/config/lander.yaml`.',
             "# Generated from the nodes' PARAMETERS (python -m ua2mdc_ros.tools.parameter_docs "
             '--write):',
             '# every parameter at its default. Node names are matched with a wildcard '
             'namespace, so the',
             '# file works under any vehicle namespace.']
    for node, spec in specs.items():
        lines += ['', f'/**/{node}:', '  ros__parameters:']
        for p in spec:
            comment = p.description + (' (run-time)' if p.runtime else '')
            lines += textwrap.wrap(comment, 95, initial_indent='    # ',
                                   subsequent_indent='    # ')
            if isinstance(p.default, FromCheckpoint):
                lines.append(f"    # {p.name}: the checkpoint's unless set here or with -p")
            else:
                lines.append(f'    {p.name}: {yaml_value(p)}')
    return '\n'.join(lines) + '\n'


def readme_table(specs) -> str:
    """Return the README's parameter table."""
    rows = ['| node | parameter | default | values | meaning |', '|---|---|---|---|---|']
    for node, spec in specs.items():
        for i, p in enumerate(spec):
            name = f'`{p.name}`' + (' (run-time)' if p.runtime else '')
            rows.append(f'| {node if i == 0 else ""} | {name} | {p.shown_default()} | '
                        f'{p.shown_values()} | {p.description} |')
    return '\n'.join(rows)


def launch_table() -> str:
    """Return the README's table of the setups' (launch files') arguments."""
    from ua2mdc_ros.ros.setups import SETUPS
    rows = ['| launch file (setup) | argument | default | meaning |', '|---|---|---|---|']
    launch_files = {name: path.name for path in sorted((ROOT / 'launch').glob('*.launch.py'))
                    for name in SETUPS if f"launch_description('{name}')" in path.read_text()}
    for name, setup in SETUPS.items():
        for i, argument in enumerate(setup.arguments):
            shown = f'`{launch_files[name]}` ({setup.description})' if i == 0 else ''
            default = argument.default if argument.default else '""'
            meaning = argument.description.replace('|', '\\|')
            rows.append(f'| {shown} | `{argument.name}` | {default} | {meaning} |')
    return '\n'.join(rows)


def with_table(readme: str, table: str, markers=(TABLE_BEGIN, TABLE_END)) -> str:
    begin, end = readme.index(markers[0]) + len(markers[0]), readme.index(markers[1])
    return readme[:begin] + '\n' + table + '\n' + readme[end:]


def readme_with_tables(readme: str, specs) -> str:
    """Return the README with its parameter and launch argument tables regenerated."""
    return with_table(with_table(readme, readme_table(specs)), launch_table(),
                      (LAUNCH_BEGIN, LAUNCH_END))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--write', action='store_true',
                        help='rewrite config/lander.yaml and the README tables (else print)')
    args = parser.parse_args(argv)
    specs = node_specs()
    if not args.write:
        print(lander_yaml(specs) + '\n' + readme_table(specs) + '\n\n' + launch_table())
        return 0
    (ROOT / 'config' / 'lander.yaml').write_text(lander_yaml(specs))
    readme = ROOT / 'README.md'
    readme.write_text(readme_with_tables(readme.read_text(), specs))
    return 0


if __name__ == '__main__':
    sys.exit(main())
