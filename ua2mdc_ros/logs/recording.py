# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Flight recordings: MCAP files with ROS 2 message schemas, as rosbag2 writes them.

Foxglove opens them, and so do `ros2 bag info` and `ros2 bag play` (rosbag2 reads MCAP):
each channel carries serialised CDR messages, each schema the message definition in the
`ros2msg` encoding (the type's .msg text followed by every type it uses).

    writer = FlightWriter('flight.mcap')                  # writing (recorder, evaluate --record)
    writer.write('/lander/command', 'std_msgs/msg/Float32MultiArray', cdr_bytes, time_ns)
    writer.close()

    for message in read_flight('flight.mcap'): ...        # reading: decoded with the schemas
    python -m ua2mdc_ros.logs.recording flight.mcap            # the monitor's landing lines again

The reader decodes with mcap_ros2's own CDR decoder from the schemas in the file (not with
rclpy), which is what a tool that knows nothing of this package does.
"""

import argparse
from pathlib import Path
import re
import sys
from typing import Dict, Iterator, NamedTuple, Optional

from ua2mdc_ros.logs.landing_log import decision_values, LandingLog
from ua2mdc_ros.wire.interface import (decode_segments, InterfaceError, parse_episode_event,
                                       UNCERTAINTY_LABELS)

# the topics a flight recording holds: relative names live under the vehicle namespace
RECORDED_TOPICS = (
    ('observation', 'std_msgs/msg/Float32MultiArray'),
    ('command', 'std_msgs/msg/Float32MultiArray'),
    ('transition', 'std_msgs/msg/Float32MultiArray'),
    ('episode', 'std_msgs/msg/String'),
    ('conditions', 'std_msgs/msg/Float32MultiArray'),
    ('odom', 'nav_msgs/msg/Odometry'),
    ('/ua2mdc/uncertainty', 'std_msgs/msg/Float32MultiArray'),
    ('/ua2mdc/training', 'std_msgs/msg/Float32MultiArray'),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
)
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
_SEPARATOR = '=' * 80


def _msg_file(package: str, name: str) -> Path:
    """
    Return the installed .msg file.

    From the ament index (a ROS install), else from the Python environment's share/ (the ROS 2
    wheels install interface packages there, unindexed).
    """
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    folders = [Path(sys.prefix) / 'share' / package]
    try:
        folders.insert(0, Path(get_package_share_directory(package)))
    except PackageNotFoundError:
        pass
    for folder in folders:
        path = folder / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise FileNotFoundError(f'no message definition for {package}/msg/{name} in '
                            f'{[str(f) for f in folders]}')


def _field_types(text: str, package: str):
    """Return the message types a .msg text uses as fields, as 'pkg/Name' (constants skipped)."""
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if '=' in line.split(None, 1)[-1].split()[0]:
            continue  # a constant: TYPE NAME=VALUE
        base = re.sub(r'\[.*\]$', '', field_type)
        base = re.sub(r'<=\d+$', '', base)
        if base in _PRIMITIVES:
            continue
        yield base if '/' in base else f'{package}/{base}'


def message_definition(type_name: str) -> str:
    """
    Return the ros2msg schema text of 'pkg/msg/Name'.

    Its .msg text, then each type it uses (depth first, once each) after a separator line and 'MSG:
    pkg/Name'.
    """
    package, _, name = type_name.split('/')
    main_text = _msg_file(package, name).read_text()
    parts, seen, pending = [main_text.strip()], set(), list(_field_types(main_text, package))
    while pending:
        dependency = pending.pop(0)
        if dependency in seen:
            continue
        seen.add(dependency)
        dep_package, dep_name = dependency.split('/')[0], dependency.split('/')[-1]
        text = _msg_file(dep_package, dep_name).read_text()
        parts.append(f'{_SEPARATOR}\nMSG: {dep_package}/{dep_name}\n{text.strip()}')
        pending.extend(_field_types(text, dep_package))
    return '\n'.join(parts) + '\n'


class FlightWriter:
    """An MCAP file of serialised ROS 2 messages (profile 'ros2', as rosbag2 writes)."""

    def __init__(self, path):
        from mcap.writer import Writer
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = self.path.open('wb')
        self.writer = Writer(self.file)
        self.writer.start(profile='ros2', library='ua2mdc_ros')
        self.schemas: Dict[str, int] = {}
        self.channels: Dict[str, int] = {}
        self.counts: Dict[str, int] = {}

    def write(self, topic: str, type_name: str, data: bytes, time_ns: int) -> None:
        if topic not in self.channels:
            if type_name not in self.schemas:
                self.schemas[type_name] = self.writer.register_schema(
                    name=type_name, encoding='ros2msg',
                    data=message_definition(type_name).encode())
            self.channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding='cdr', schema_id=self.schemas[type_name])
            self.counts[topic] = 0
        self.writer.add_message(channel_id=self.channels[topic], log_time=int(time_ns),
                                data=bytes(data), publish_time=int(time_ns),
                                sequence=self.counts[topic])
        self.counts[topic] += 1

    def write_message(self, topic: str, message, time_ns: int) -> None:
        """Write a ROS message object (rclpy's serialisation gives the CDR bytes)."""
        from rclpy.serialization import serialize_message
        module = type(message).__module__.split('.')
        type_name = f'{module[0]}/msg/{type(message).__name__}'
        self.write(topic, type_name, serialize_message(message), time_ns)

    def close(self) -> None:
        if self.file.closed:
            return
        self.writer.finish()
        self.file.close()


class EpisodeRecorder:
    """
    Writes in-process episodes (`evaluate --record`) as the nodes would publish them.

    The same topics, messages and episode events, stamped with simulated time (one step of 1 /
    step_hz seconds, continuing across episodes). An observer for run_episode.
    """

    def __init__(self, writer: FlightWriter, namespace: str = '/lander', step_hz: float = 50.0,
                 weights_version: int = 0):
        self.writer = writer
        self.base = namespace.rstrip('/')
        self.step_ns = int(round(1e9 / step_hz))
        self.time_ns = 0
        self.episode = 0
        self.weights_version = weights_version
        self.start_info: dict = {}
        self.transitions_sent = 0

    def _write(self, topic: str, message) -> None:
        self.writer.write_message(topic, message, self.time_ns)

    def _event(self, fields: dict) -> None:
        from std_msgs.msg import String
        from ua2mdc_ros.wire.interface import episode_event
        self._write(f'{self.base}/episode', String(data=episode_event(**fields)))

    def on_reset(self, obs, info) -> None:
        from ua2mdc_ros.ros.ros_messages import to_float32_multiarray
        from ua2mdc_ros.wire.interface import CONDITION_LABELS, encode_segments, OBSERVATION_LABEL
        self.episode += 1
        self.start_info = {'episode': self.episode, 'wind_power': info['wind_power'],
                           'turbulence_power': info['turbulence_power']}
        self._event({'event': 'start', **self.start_info})
        self._write(f'{self.base}/conditions', to_float32_multiarray(*encode_segments(
            (label, [info[label]]) for label in CONDITION_LABELS)))
        self._write(f'{self.base}/observation', to_float32_multiarray(
            *encode_segments([(OBSERVATION_LABEL, obs)])))

    def on_step(self, obs, action, diagnostics, reward, next_obs, terminated, truncated,
                info) -> None:
        from ua2mdc_ros.ros.ros_messages import to_float32_multiarray
        from ua2mdc_ros.wire.interface import (COMMAND_LABEL, encode_segments, encode_transition,
                                               encode_uncertainty, OBSERVATION_LABEL)
        self._write('/ua2mdc/uncertainty', to_float32_multiarray(
            *encode_uncertainty(diagnostics, self.weights_version, explore=False,
                                vehicle=self.base)))
        self._write(f'{self.base}/command', to_float32_multiarray(
            *encode_segments([(COMMAND_LABEL, action)])))
        self.time_ns += self.step_ns
        self._write(f'{self.base}/transition', to_float32_multiarray(*encode_transition(
            obs, action, reward, next_obs, terminated, truncated, seq=self.transitions_sent)))
        self.transitions_sent += 1
        if terminated or truncated:
            self._event({'event': 'end', **self.start_info, 'outcome': info['outcome'],
                         'return': info['episode_return'], 'steps': info['episode_steps'],
                         'success': info['success'], 'fallbacks': 0})
        else:
            self._write(f'{self.base}/observation', to_float32_multiarray(
                *encode_segments([(OBSERVATION_LABEL, next_obs)])))


class RecordedMessage(NamedTuple):
    topic: str
    type_name: str
    time_ns: int
    message: object        # decoded from the schema: fields as attributes


def read_flight(path, topics=None) -> Iterator[RecordedMessage]:
    """Every message of a recording in log-time order, decoded from the file's own schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=topics, log_time_order=True):
            yield RecordedMessage(channel.topic, schema.name, message.log_time, decoded)


def segments_of(message) -> Dict[str, list]:
    """Return a decoded Float32MultiArray's segments by label (the package's array convention)."""
    layout = [(dim.label, int(dim.size)) for dim in message.layout.dim]
    return {k: v.tolist() for k, v in decode_segments(layout, list(message.data), ()).items()}


def landing_lines(path, namespace: str = '/lander'):
    """Replay a recording into the monitor's landing lines and summary."""
    base = namespace.rstrip('/')
    log, lines = LandingLog(), []
    for record in read_flight(path, topics=['/ua2mdc/uncertainty', f'{base}/episode']):
        if record.topic == '/ua2mdc/uncertainty':
            try:
                values = decode_segments([(d.label, int(d.size)) for d in
                                          record.message.layout.dim],
                                         list(record.message.data), UNCERTAINTY_LABELS)
            except InterfaceError:
                continue
            log.on_uncertainty(decision_values(values), record.time_ns / 1e9)
        else:
            try:
                line = log.on_episode(parse_episode_event(record.message.data),
                                      record.time_ns / 1e9)
            except InterfaceError:
                continue
            if line is not None:
                lines.append(line)
    if log.landings:
        lines.append(log.summary_line())
    return lines


def main(argv: Optional[list] = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m ua2mdc_ros.logs.recording',
        description='Print the landings of a flight recording as the monitor printed them, '
                    'and how many messages each topic holds.')
    parser.add_argument('recording', type=Path)
    parser.add_argument('--namespace', default='/lander')
    args = parser.parse_args(argv)
    if not args.recording.is_file():
        print(f'recording: no such file {args.recording}', file=sys.stderr)
        return 2
    counts: Dict[str, int] = {}
    for record in read_flight(args.recording):
        counts[record.topic] = counts.get(record.topic, 0) + 1
    for topic, count in sorted(counts.items()):
        print(f'{topic}: {count} messages')
    for line in landing_lines(args.recording, args.namespace):
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
