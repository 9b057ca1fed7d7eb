# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
`export`: write a checkpoint's whole decision as one ONNX graph (policies.files.export).

    export models/ua2mdc_lander.pt policy.onnx
    ros2 run ua2mdc_ros policy_node --ros-args -p backend:=onnx -p checkpoint:=policy.onnx

The onnx backend of policy_node then flies it with onnxruntime, without PyTorch on the
vehicle's computer (pip install onnxruntime numpy, or the package's `onnx` extra).
"""

import argparse
from pathlib import Path
import sys

from ua2mdc_ros.tools.cli import one_line_errors


@one_line_errors('export')
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='export', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoint', type=Path, help='a ua2mdc, td3 or ddpg checkpoint (.pt)')
    parser.add_argument('output', type=Path, help='the ONNX file to write')
    args = parser.parse_args(argv)
    try:
        import onnx  # noqa: F401  (the exporter writes through it)
    except ImportError:
        print('export: needs the onnx package (pip install onnx onnxruntime)', file=sys.stderr)
        return 2
    from policies.safety.alarm import calibration_from_metadata
    from policies.files.checkpoint import load_agent, read_checkpoint
    from policies.files.export import export_onnx
    if not args.checkpoint.is_file():
        print(f'export: no checkpoint at {args.checkpoint}', file=sys.stderr)
        return 2
    try:
        saved = read_checkpoint(args.checkpoint)
        agent = load_agent(args.checkpoint, buffer_size=1)
    except ValueError as error:
        print(f'export: {args.checkpoint}: {error}', file=sys.stderr)
        return 2
    version = int(saved.get('metadata', {}).get('weights_version', 0))
    alarm = calibration_from_metadata(saved.get('metadata'))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(agent, args.output, weights_version=version, alarm=alarm)
    print(f'export: wrote {args.output} ({agent.algorithm}, {agent.parameter_count():,} '
          f'parameters, weights version {version})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
