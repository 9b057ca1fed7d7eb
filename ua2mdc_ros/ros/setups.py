# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The package's two ready-made setups, described once: the demo flight and training through ROS.

A setup is its arguments and its nodes (executable, namespace, parameters on top of
config/lander.yaml). launch/lander_demo.launch.py and launch/train.launch.py build their launch
descriptions from it, and `python -m ua2mdc_ros.ros.setups` starts the same nodes as separate
processes for installs without `ros2 launch` (scripts/demo.sh and scripts/train_ros.sh run it),
so a launch file and its script cannot start different nodes or parameters.

    python -m ua2mdc_ros.ros.setups demo episodes:=5 mode:=realtime record:=flight.mcap
    python -m ua2mdc_ros.ros.setups train episodes:=600
    python -m ua2mdc_ros.ros.setups demo --print      # the command lines only

A setup ends when its monitor has seen `episodes` landings; the other nodes then get SIGINT, as
Ctrl-C gives every node.
"""

import argparse
from dataclasses import dataclass
from pathlib import Path
import signal
import subprocess
import sys
from typing import Dict, List, Optional, Tuple, Union

PACKAGE = 'ua2mdc_ros'


@dataclass(frozen=True)
class Argument:
    """A value the user may set when starting a setup (`name:=value`)."""

    name: str
    default: str
    description: str


@dataclass(frozen=True)
class FromArgument:
    """A parameter or namespace whose value is the argument `name`'s."""

    name: str


Value = Union[str, int, float, FromArgument]


@dataclass(frozen=True)
class NodeLaunch:
    """One node of a setup: what to start, where, with what on top of config/lander.yaml."""

    executable: str
    namespace: Value = 'lander'
    parameters: Tuple[Tuple[str, Value], ...] = ()
    params_file: bool = True          # config/lander.yaml first, then `parameters`
    only_if: Optional[str] = None     # started only when this argument is not empty
    ends_setup: bool = False          # when it exits, the setup stops the other nodes


@dataclass(frozen=True)
class Setup:
    description: str
    arguments: Tuple[Argument, ...]
    nodes: Tuple[NodeLaunch, ...]


EPISODES = FromArgument('episodes')

SETUPS: Dict[str, Setup] = {
    'demo': Setup(
        'fly the windy lander with the shipped policy and summarise the landings',
        (Argument('namespace', 'lander', 'the vehicle namespace'),
         Argument('episodes', '5', 'landings to fly (0: until Ctrl-C)'),
         Argument('mode', 'realtime', 'realtime (50 Hz) | lockstep (as fast as the loop allows)'),
         Argument('record', '', 'an MCAP file to record the flight to ("": no recording)')),
        (NodeLaunch('policy_node', FromArgument('namespace')),
         NodeLaunch('monitor', FromArgument('namespace'), (('episodes', EPISODES),),
                    params_file=False, ends_setup=True),
         NodeLaunch('recorder', FromArgument('namespace'),
                    (('output', FromArgument('record')), ('episodes', EPISODES)),
                    params_file=False, only_if='record'),
         NodeLaunch('sim_bridge', FromArgument('namespace'),
                    (('episodes', EPISODES), ('mode', FromArgument('mode')))))),
    'train': Setup(
        'train UA2-MDC through ROS from scratch, resuming where it stopped',
        (Argument('episodes', '600', 'training episodes (0: until Ctrl-C)'),
         Argument('checkpoint_dir', 'trainer_checkpoints', "the trainer's folder for latest.pt "
                  'and resume.pt, relative to where you start it (delete it to start afresh)')),
        # the trainer listens to the vehicles of its vehicle_namespaces (lander.yaml: /lander)
        (NodeLaunch('trainer_node', '', (('checkpoint_dir', FromArgument('checkpoint_dir')),)),
         NodeLaunch('policy_node', 'lander', (('mode', 'explore'), ('checkpoint', 'none'),
                                              ('follow_trainer', True))),
         NodeLaunch('monitor', 'lander', (('episodes', EPISODES),), params_file=False,
                    ends_setup=True),
         NodeLaunch('sim_bridge', 'lander', (('episodes', EPISODES), ('mode', 'lockstep'),
                                             ('wait_for_trainer', True))))),
}


def resolve(value: Value, arguments: Dict[str, str]):
    return arguments[value.name] if isinstance(value, FromArgument) else value


def argument_values(setup: Setup, given: List[str]) -> Dict[str, str]:
    """Return the setup's arguments, `name:=value` items of `given` over the defaults."""
    values = {a.name: a.default for a in setup.arguments}
    for item in given:
        name, sep, value = item.partition(':=')
        if not sep or name not in values:
            raise ValueError(f"{item!r} is not one of this setup's arguments: "
                             + ', '.join(f'{n}:=...' for n in values))
        values[name] = value
    return values


def command_lines(setup: Setup, arguments: Dict[str, str], bin_dir: Path,
                  params_file: Path) -> List[Tuple[NodeLaunch, List[str]]]:
    """Return each started node with its command line, as `ros2 run` would start it."""
    started = []
    for node in setup.nodes:
        if node.only_if and not arguments[node.only_if]:
            continue
        line = [str(bin_dir / node.executable), '--ros-args']
        namespace = resolve(node.namespace, arguments)
        line += ['-r', f'__ns:=/{namespace.strip("/")}']
        if node.params_file:
            line += ['--params-file', str(params_file)]
        for name, value in node.parameters:
            value = resolve(value, arguments)
            # "" must reach the node as an empty string, not as YAML's null
            line += ['-p', f'{name}:={value}' if value != '' else f'{name}:=""']
        started.append((node, line))
    return started


def installed_paths() -> Tuple[Path, Path]:
    """Return where `ros2 run` finds the executables, and the installed config/lander.yaml."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        prefix = Path(get_package_prefix(PACKAGE))
    except (PackageNotFoundError, OSError):
        raise ValueError(f'{PACKAGE} is not installed: build it and source install/setup.bash '
                         '(bash scripts/setup.sh does both)') from None
    return prefix / 'lib' / PACKAGE, prefix / 'share' / PACKAGE / 'config' / 'lander.yaml'


SIGTERM_AFTER_S = 5.0   # as ros2 launch: SIGINT, then SIGTERM after 5 s, then SIGKILL after 5
SIGKILL_AFTER_S = 5.0


def stop_all(processes, names) -> None:
    """Stop the running nodes as ros2 launch does: SIGINT, then SIGTERM, then SIGKILL."""
    import time
    for escalation, grace in ((signal.SIGINT, SIGTERM_AFTER_S), (signal.SIGTERM, SIGKILL_AFTER_S),
                              (signal.SIGKILL, 0.0)):
        running = [p for p in processes if p.poll() is None]
        if not running:
            return
        if escalation != signal.SIGINT:
            print(f"setups: {', '.join(names[p] for p in running)} still running: "
                  f'{escalation.name}', file=sys.stderr, flush=True)
        for process in running:
            process.send_signal(escalation)
        if escalation == signal.SIGKILL:
            for process in running:
                process.wait()   # reaped, so its exit code is known
            return
        end = time.monotonic() + grace
        while time.monotonic() < end and any(p.poll() is None for p in running):
            time.sleep(0.05)


def run(started: List[Tuple[NodeLaunch, List[str]]]) -> int:
    """
    Start the nodes in order; when an ending node exits, or on SIGINT or SIGTERM, stop the rest.

    Stopping is ros2 launch's: SIGINT to every node, SIGTERM to those still running after
    SIGTERM_AFTER_S, SIGKILL after SIGKILL_AFTER_S more. -> 0 when every node exited 0.
    """
    import time
    processes, names = [], {}
    stop = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        for node, line in started:
            process = subprocess.Popen(line)
            processes.append((node, process))
            names[process] = node.executable
        ending = [p for node, p in processes if node.ends_setup]
        while not stop and any(p.poll() is None for p in ending):
            time.sleep(0.05)
    finally:
        stop_all([p for _, p in processes], names)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    codes = {names[p]: p.returncode for _, p in processes}
    failed = {name: code for name, code in codes.items() if code != 0}
    if failed:
        print(f'setups: exit codes {failed}', file=sys.stderr)
    return 1 if failed else 0


def launch_description(name: str):
    """Return the setup `name` as a LaunchDescription (what its launch file returns)."""
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, Shutdown
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration, NotEqualsSubstitution
    from launch_ros.actions import Node

    def value(v):
        return LaunchConfiguration(v.name) if isinstance(v, FromArgument) else v

    setup = SETUPS[name]
    params_file = os.path.join(get_package_share_directory(PACKAGE), 'config', 'lander.yaml')
    entities = [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description)
                for a in setup.arguments]
    for node in setup.nodes:
        parameters = [params_file] if node.params_file else []
        if node.parameters:
            parameters.append({name: value(v) for name, v in node.parameters})
        options = {}
        if node.only_if:
            options['condition'] = IfCondition(
                NotEqualsSubstitution(LaunchConfiguration(node.only_if), ''))
        if node.ends_setup:
            options['on_exit'] = Shutdown()
        entities.append(Node(package=PACKAGE, executable=node.executable,
                             namespace=value(node.namespace), parameters=parameters,
                             output='screen', **options))
    return LaunchDescription(entities)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='setups', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('setup', choices=sorted(SETUPS))
    parser.add_argument('arguments', nargs='*', metavar='name:=value',
                        help='; '.join(f'{name}: ' + ', '.join(
                            f'{a.name} ({a.description}; default {a.default!r})'
                            for a in s.arguments) for name, s in SETUPS.items()))
    parser.add_argument('--print', action='store_true', help='print the command lines only')
    args = parser.parse_intermixed_args(argv)
    setup = SETUPS[args.setup]
    try:
        started = command_lines(setup, argument_values(setup, args.arguments), *installed_paths())
    except ValueError as error:
        print(f'setups: {error}', file=sys.stderr)
        return 2
    if args.print:
        for _, line in started:
            print(' '.join(line))
        return 0
    return run(started)


if __name__ == '__main__':
    sys.exit(main())
