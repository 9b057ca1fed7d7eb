# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The decision without PyTorch: an exported ONNX graph run by onnxruntime (torch-free).

`OnnxPolicy` offers what the policy node asks of an agent (act, check_obs, sizes, bounds,
parameter_count), so `PolicyRuntime` and every parameter, topic, safety check and diagnostic
work the same with either backend. The parameter noise of the candidates is drawn here with
NumPy (factorised Gaussian, f(eps) = sign(eps) sqrt(|eps|)) and fed to the graph; see
policies.export for the graph's inputs and outputs. This backend flies the weights it was
exported with: weight messages from a trainer are refused (and counted) by the policy node.
"""

import json
from pathlib import Path
from typing import Tuple

import numpy as np
from policies.alarm import calibration_from_metadata
from policies.decisions import resolve_decision
from policies.diagnostics import DecisionDiagnostics
from policies.inputs import check_observation

METADATA_KEY = 'ua2mdc'  # = policies.export.METADATA_KEY (that module imports torch)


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
        self.obs_dim = int(meta['obs_dim'])
        self.action_low = [float(v) for v in meta['action_low']]
        self.action_high = [float(v) for v in meta['action_high']]
        self.action_dim = len(self.action_low)
        self.config = meta['config']
        self.weights_version = int(meta['weights_version'])
        self._parameter_count = int(meta['parameter_count'])
        self.noise_inputs = [(name, int(width)) for name, width in meta['noise_inputs']]
        self.alarm = calibration_from_metadata(meta)   # its crash alarm (None: not calibrated)
        self.rng = np.random.default_rng(seed)

    def parameter_count(self) -> int:
        return self._parameter_count

    def check_obs(self, obs, name: str = 'observation') -> np.ndarray:
        return check_observation(obs, self.obs_dim, name)

    def scaled_noise(self, rows: int, width: int) -> np.ndarray:
        eps = self.rng.standard_normal((rows, width)).astype(np.float32)
        return np.copysign(np.sqrt(np.abs(eps)), eps)

    def candidate_noise(self, explore: bool, num_candidates: int) -> dict:
        """
        Exploration.

        num_candidates noisy draws. Deployment: the noise-free action (zero noise) plus
        num_candidates - 1 noisy draws, as UA2MDC.act.
        """
        noisy = num_candidates if explore else num_candidates - 1
        feed = {}
        for name, width in self.noise_inputs:
            rows = self.scaled_noise(noisy, width)
            if not explore:
                rows = np.concatenate([np.zeros((1, width), np.float32), rows])
            feed[name] = rows
        return feed

    def act(self, obs, explore: bool = True, alpha: float = None, ucb_lambda: float = None,
            num_candidates: int = None, noise: dict = None, random_warmup: bool = False
            ) -> Tuple[np.ndarray, DecisionDiagnostics]:
        """
        Decide as UA2MDC.act / TD3.act do (deployment and exploration).

        `noise` overrides the drawn noise (UA2-MDC: {input name: (C, width)}; TD3/DDPG:
        {'action_noise': (A,)}). random_warmup does not arise: exported weights are trained
        weights.
        """
        c = self.config
        obs = self.check_obs(obs)
        if self.algorithm == 'ua2mdc':
            alpha, ucb_lambda, num = resolve_decision(c, explore, alpha, ucb_lambda,
                                                      num_candidates)
            feed = {'observation': obs, 'alpha': np.array(alpha, np.float32),
                    'ucb_lambda': np.array(ucb_lambda, np.float32),
                    **(noise if noise is not None else self.candidate_noise(explore, num))}
        else:
            alpha, ucb_lambda = 1.0, 0.0
            if noise is not None:
                action_noise = np.asarray(noise['action_noise'], np.float32)
            elif explore and c['exploration_noise'] > 0:
                action_noise = self.rng.normal(0.0, c['exploration_noise'],
                                               self.action_dim).astype(np.float32)
            else:
                action_noise = np.zeros(self.action_dim, np.float32)
            feed = {'observation': obs, 'action_noise': action_noise}
        command, cvar_mean, epistemic, score, aleatoric, spread = self.session.run(None, feed)
        diagnostics = DecisionDiagnostics(
            cvar_mean=float(cvar_mean), epistemic_std=float(epistemic), ucb_score=float(score),
            aleatoric_spread=float(aleatoric), candidate_spread=float(spread),
            alpha=float(alpha), ucb_lambda=float(ucb_lambda))
        return command, diagnostics
