# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The whole decision as one ONNX graph, for a vehicle computer without PyTorch.

    export_onnx(agent, 'policy.onnx', weights_version=0)

Each algorithm builds its own graph (`agent.decision_graph()`: UA2MDC's takes the observation,
alpha, lambda and its candidates' parameter noise; TD3's the observation and its action noise).
Every graph has the same outputs: `command` (action_dim,) in vehicle units, then the
uncertainty terms of /ua2mdc/uncertainty for the chosen action: `cvar_mean`, `epistemic_std`,
`ucb_score`, `aleatoric_spread`, `candidate_spread` (TD3 and DDPG report the critics' mean and
std of Q, as TD3.act does).

The model's metadata (`ua2mdc` key, JSON) carries what the runtime needs: algorithm, sizes,
bounds, the configuration (the decision defaults), parameter count, weights version, how to
draw each noise input (policies.decisions.NoiseInput) and the crash alarm's calibration.
"""

import json
from typing import Optional
import warnings

from policies.agent import DecisionGraph, OffPolicyAgent
from policies.config import config_to_dict
from policies.registry import decision_settings_of
from policies.safety.alarm import AlarmCalibration, CALIBRATION_KEY
import torch

OUTPUTS = ('command', 'cvar_mean', 'epistemic_std', 'ucb_score', 'aleatoric_spread',
           'candidate_spread')
METADATA_KEY = 'ua2mdc'
OPSET = 17


def export_metadata(agent: OffPolicyAgent, graph: DecisionGraph, weights_version: int,
                    alarm: Optional[AlarmCalibration] = None) -> dict:
    """Return what the ONNX runtime needs beside the graph (the crash alarm runs beside it)."""
    return {
        'algorithm': agent.algorithm, 'obs_dim': agent.obs_dim,
        'action_low': agent.action_low, 'action_high': agent.action_high,
        'config': agent.config if isinstance(agent.config, dict) else config_to_dict(agent.config),
        'parameter_count': agent.parameter_count(),
        'weights_version': int(weights_version),
        'noise_inputs': [noise._asdict() for noise in graph.noise_inputs],
        'decision_settings': list(decision_settings_of(agent)),
        'deploy_only': bool(getattr(agent, 'deploy_only', False)),
        **({CALIBRATION_KEY: alarm.to_dict()} if alarm is not None else {}),
    }


def export_onnx(agent: OffPolicyAgent, path, weights_version: int = 0,
                alarm: Optional[AlarmCalibration] = None) -> None:
    """Write the agent's decision (module docstring) to an ONNX file, with its crash alarm."""
    import onnx
    graph = agent.decision_graph()
    module = graph.module
    module.eval()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter('ignore')  # the TorchScript exporter's deprecation notices
        torch.onnx.export(module, graph.example_inputs, str(path), input_names=graph.input_names,
                          output_names=list(OUTPUTS + graph.extra_outputs),
                          dynamic_axes=graph.dynamic_axes, opset_version=OPSET, dynamo=False)
    model = onnx.load(str(path))
    entry = model.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = json.dumps(export_metadata(agent, graph, weights_version, alarm))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
