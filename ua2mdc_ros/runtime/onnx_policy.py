# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The decision without PyTorch: an exported ONNX graph run by onnxruntime (torch-free).

`OnnxPolicy` offers what the policy node asks of an agent (act, check_obs, sizes, bounds,
parameter_count), so `PolicyRuntime` and every parameter, topic, safety check and diagnostic
work the same with either backend. The graph's random inputs are drawn here with NumPy as its
metadata describes them (policies.decisions.draw_noise), and a risk-aware algorithm's settings
are resolved as the torch backend resolves them; see policies.files.export for the outputs. This
backend flies the weights it was exported with: weight messages from a trainer are refused
(and counted) by the policy node.
"""

import json
from pathlib import Path
from typing import Tuple

import numpy as np
from policies.decisions import DecisionDiagnostics, draw_noise, NoiseInput, resolve_decision
from policies.limits import check_observation
from policies.registry import algorithm_spec, RISK_SETTINGS
from policies.safety.alarm import calibration_from_metadata

METADATA_KEY = 'ua2mdc'  # = policies.files.export.METADATA_KEY (that module imports torch)


class OnnxPolicy:
    def __init__(self, path, seed: int = 0, threads: int = 1):
        import onnxruntime
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        self.session = onnxruntime.InferenceSession(str(path), options,
                                                    providers=['CPUExecutionProvider'])
        metadata = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in metadata:
            raise ValueError(f'{path} is not an exported ua2mdc policy (no {METADATA_KEY!r} '
                             'metadata); make one with `export CHECKPOINT OUT.onnx`')
        meta = json.loads(metadata[METADATA_KEY])
        self.path = Path(path)
        self.algorithm = meta['algorithm']
        # files exported before these keys: their algorithm's settings, and six outputs
        self.decision_settings = tuple(meta['decision_settings'] if 'decision_settings' in meta
                                       else algorithm_spec(self.algorithm).decision_settings)
        self.risk_aware = set(RISK_SETTINGS) <= set(self.decision_settings)
        self.deploy_only = bool(meta.get('deploy_only', False))
        self.output_names = [o.name for o in self.session.get_outputs()]
        # a crowd's graph (policies/safety/crowd.py) says who flew; its alpha and lambda are its
        # rule's
        self.crowd = 'member' in self.output_names   # = policies.safety.crowd.MEMBER_OUTPUT
        self.obs_dim = int(meta['obs_dim'])
        self.action_low = [float(v) for v in meta['action_low']]
        self.action_high = [float(v) for v in meta['action_high']]
        self.action_dim = len(self.action_low)
        self.config = meta['config']
        if self.crowd:   # its min-Q judges (TD3's) score a mean: alpha 1, as TD3 reports
            rule = self.config['rule']
            self.crowd_alpha = float(rule['alpha']) \
                if self.config.get('judge_kind', 'cvar') == 'cvar' else 1.0
            self.crowd_lambda = float(rule['ucb_lambda'])
        self.weights_version = int(meta['weights_version'])
        self._parameter_count = int(meta['parameter_count'])
        self.noise_inputs = [NoiseInput.from_dict(noise) for noise in meta['noise_inputs']]
        self.alarm = calibration_from_metadata(meta)   # its crash alarm (None: not calibrated)
        self.rng = np.random.default_rng(seed)

    def parameter_count(self) -> int:
        return self._parameter_count

    def check_obs(self, obs, name: str = 'observation') -> np.ndarray:
        return check_observation(obs, self.obs_dim, name)

    def act(self, obs, explore: bool = True, alpha: float = None, ucb_lambda: float = None,
            num_candidates: int = None, noise: dict = None, random_warmup: bool = False
            ) -> Tuple[np.ndarray, DecisionDiagnostics]:
        """
        Decide as UA2MDC.act / TD3.act do (deployment and exploration).

        `noise` overrides the drawn noise (UA2-MDC: {input name: (C, width)}; TD3/DDPG:
        {'action_noise': (A,)}). random_warmup does not arise: exported weights are trained
        weights.
        """
        obs = self.check_obs(obs)
        if explore and self.deploy_only:
            raise ValueError(f'this {self.algorithm} flies deployed only: it does not explore')
        if self.risk_aware:
            alpha, ucb_lambda, num = resolve_decision(self.config, explore, alpha, ucb_lambda,
                                                      num_candidates)
            feed = {'alpha': np.array(alpha, np.float32),
                    'ucb_lambda': np.array(ucb_lambda, np.float32)}
        else:
            alpha, ucb_lambda, num, feed = 1.0, 0.0, 1, {}
        feed['observation'] = obs
        feed.update(noise if noise is not None else
                    draw_noise(self.rng, self.noise_inputs, explore, num))
        out = dict(zip(self.output_names, self.session.run(None, feed)))
        crowd = self.crowd
        if crowd:
            alpha, ucb_lambda = self.crowd_alpha, self.crowd_lambda
        diagnostics = DecisionDiagnostics(
            cvar_mean=float(out['cvar_mean']), epistemic_std=float(out['epistemic_std']),
            ucb_score=float(out['ucb_score']), aleatoric_spread=float(out['aleatoric_spread']),
            candidate_spread=float(out['candidate_spread']), alpha=float(alpha),
            ucb_lambda=float(ucb_lambda),
            member_spread=float(out['candidate_spread']) if crowd else 0.0,
            member=float(out['member']) if crowd else 0.0)
        # onnxruntime's tanh can return 1 + one ulp: clipped to the bounds, as torch's never
        # leaves them (the runtime's check would take such a command for a bad one)
        return np.clip(out['command'], self.action_low, self.action_high), diagnostics
