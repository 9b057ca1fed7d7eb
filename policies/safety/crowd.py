# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
A crowd: several trained policies flown as one decision.

    crowd = crowd_from_checkpoints([ua2mdc_seed3, td3_seed2], judges=[ua2mdc_seed3],
                                   rule=CrowdRule('gated', gate=0.12, margin=5.0))
                                   # (policies.files.checkpoint; make_crowd from files)
    command, diagnostics = crowd.act(observation)

- **Members** propose: each member is a trained policy's deployed actor (UA2-MDC's noise-free
  mean weights, TD3's or DDPG's actor), an MLP with ReLU between layers and tanh on the unit
  action. Their layers are stacked, so all members act in one batched matmul per layer.
- **Judges** score: the critics of trained policies, stacked into one ensemble. UA2-MDC's
  quantile critics judge by eq. (9), `mean_k CVaR_alpha + lambda * std_k CVaR_alpha` over all
  judges' critics; TD3's twin critics by the mean over judges of their clipped double-Q,
  `min(Q_1, Q_2)`. All judges are of one kind.
- **The rule** picks the command among the members' mean action and each member's own:
  `mean`: the mean, always; `judged`: the member the judges score highest; `gated`: the mean
  while the members agree (their spread at most `gate`), and while they disagree the member the
  judges score highest, if it beats the mean's own score by more than `margin`.

The spread is the std across members of their unit actions, mean over the action's axes. Why
a gate: the members' mean lands best where they were trained, and the judges' caution pays
where the vehicle meets conditions unlike its training, which is when the members disagree.
The judges score the command that flies under every rule, so /ua2mdc/uncertainty always
carries its CVaR and epistemic spread.

A crowd decides deployed only (no exploration) and takes no run-time decision settings: the
rule, alpha and lambda travel in its file (`crowd_to_dict`, read back with the same refusals as
a checkpoint: sizes, bounds, finite weights, digest, and no code on load).
"""

from dataclasses import asdict, dataclass
import math
from typing import Optional, Sequence, Tuple

import numpy as np
from policies.agent import DecisionGraph
from policies.decisions import DecisionDiagnostics
from policies.limits import check_observation
from policies.losses import cvar_weights
from policies.networks import ActionScaler
import torch
from torch import nn

RULES = ('mean', 'judged', 'gated')
JUDGE_KINDS = ('cvar', 'min_q')       # UA2-MDC's quantile critics; TD3's twin critics
MAX_MEMBERS = 16
MAX_JUDGES = 16
# outputs of a crowd's exported graph: policies.files.export.OUTPUTS, then which member flew
MEMBER_OUTPUT = 'member'


@dataclass(frozen=True)
class CrowdRule:
    """How a crowd chooses its command (module docstring)."""

    name: str = 'mean'
    alpha: float = 0.1        # the cvar judges' CVaR level
    ucb_lambda: float = 0.0   # ... and their lambda (0: the highest mean CVaR)
    gate: float = 0.0         # gated: the judges decide only while the spread exceeds this
    margin: float = 0.0       # gated: a member displaces the mean only by scoring this higher

    def validate(self, has_judges: bool) -> None:
        if self.name not in RULES:
            raise ValueError(f'crowd rule must be one of {RULES}, got {self.name!r}'[:200])
        values = (self.alpha, self.ucb_lambda, self.gate, self.margin)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   for v in values):
            raise ValueError('crowd rule settings must be finite numbers')
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f'crowd alpha must lie in (0, 1], got {self.alpha}')
        if self.gate < 0.0 or self.margin < 0.0:
            raise ValueError('crowd gate and margin must be >= 0')
        if self.name != 'mean' and not has_judges:
            raise ValueError(f"crowd rule {self.name!r} needs judges; 'mean' needs none")


def stack_layers(per_member: Sequence[Sequence[Tuple[torch.Tensor, torch.Tensor]]]):
    """Return [(weight (E, in, out), bias (E, 1, out))] of E members' layers, or ValueError."""
    shapes = [[tuple(w.shape) for w, _ in layers] for layers in per_member]
    if any(s != shapes[0] for s in shapes):
        raise ValueError(f'members differ in their layer sizes ({shapes[0]} vs others): a '
                         'crowd stacks members of one architecture')
    stacked = []
    for index in range(len(shapes[0])):
        weight = torch.stack([layers[index][0].t() for layers in per_member])
        bias = torch.stack([layers[index][1].reshape(1, -1) for layers in per_member])
        stacked.append((weight.float().contiguous(), bias.float().contiguous()))
    return stacked


class Crowd(nn.Module):
    """
    Members, judges and a rule: one decision (module docstring).

    members: per member, its layers [(weight (out, in), bias (out,))]; judge_layers: the judges'
    critics as EnsembleCritic layers [(weight (K, in, out), bias (K, 1, out))] with K critics in
    all (judge_groups judges of K / judge_groups critics each), or None.
    """

    algorithm = 'crowd'
    deploy_only = True
    num_updates = 0          # it learns nothing itself; its members' updates are in `sources`
    decision_settings = ()   # nothing per decision: the rule travels in the file

    def __init__(self, members, obs_dim: int, action_low, action_high,
                 rule: CrowdRule = CrowdRule(), judge_layers=None, judge_kind: str = 'cvar',
                 judge_groups: int = 0, sources: Optional[dict] = None):
        super().__init__()
        if not 1 <= len(members) <= MAX_MEMBERS:
            raise ValueError(f'a crowd has 1-{MAX_MEMBERS} members, got {len(members)}')
        self.obs_dim = int(obs_dim)
        self.scaler = ActionScaler(action_low, action_high)
        self.action_low = [float(v) for v in self.scaler.low]
        self.action_high = [float(v) for v in self.scaler.high]
        self.action_dim = len(self.action_low)
        self.num_members = len(members)
        actor = stack_layers(members)
        if actor[0][0].shape[1] != self.obs_dim or actor[-1][0].shape[2] != self.action_dim:
            raise ValueError(f'members map {actor[0][0].shape[1]} observations to '
                             f'{actor[-1][0].shape[2]} actions; the crowd flies {self.obs_dim} '
                             f'to {self.action_dim}')
        self.actor_weights = nn.ParameterList(nn.Parameter(w, requires_grad=False)
                                              for w, _ in actor)
        self.actor_biases = nn.ParameterList(nn.Parameter(b, requires_grad=False)
                                             for _, b in actor)
        self.judge_kind = judge_kind
        self.judge_groups = int(judge_groups) if judge_layers else 0
        judge_layers = judge_layers or []
        if judge_kind not in JUDGE_KINDS:
            raise ValueError(f'judge kind must be one of {JUDGE_KINDS}, got {judge_kind!r}')
        if judge_layers:
            critics = judge_layers[0][0].shape[0]
            if judge_layers[0][0].shape[1] != self.obs_dim + self.action_dim:
                raise ValueError('judges score other observation or action sizes than the '
                                 'members fly')
            if not 1 <= self.judge_groups <= MAX_JUDGES or critics % self.judge_groups:
                raise ValueError(f'{critics} critics cannot be {self.judge_groups} judges')
            if judge_kind == 'min_q' and judge_layers[-1][0].shape[2] != 1:
                raise ValueError('min_q judges have one Q per critic')
        self.judge_weights = nn.ParameterList(nn.Parameter(w.float().contiguous(),
                                                           requires_grad=False)
                                              for w, _ in judge_layers)
        self.judge_biases = nn.ParameterList(nn.Parameter(b.float().contiguous(),
                                                          requires_grad=False)
                                             for _, b in judge_layers)
        self.num_quantiles = int(judge_layers[-1][0].shape[2]) if judge_layers else 0
        rule.validate(bool(judge_layers))
        self.rule = rule
        if judge_kind == 'cvar' and judge_layers:
            self.register_buffer('cvar_w', cvar_weights(rule.alpha, self.num_quantiles).clone())
        else:
            self.register_buffer('cvar_w', torch.zeros(max(self.num_quantiles, 1)))
        self.sources = dict(sources or {'members': [], 'judges': []})
        # what a policy node logs as its settings, and an exported crowd's metadata carries
        self.config = {'rule': asdict(rule), 'judge_kind': judge_kind,
                       'num_members': self.num_members, 'num_critics': self.num_critics}

    @property
    def has_judges(self) -> bool:
        return len(self.judge_weights) > 0

    @property
    def num_critics(self) -> int:
        return int(self.judge_weights[0].shape[0]) if self.has_judges else 0

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def check_obs(self, obs, name: str = 'observation') -> np.ndarray:
        return check_observation(obs, self.obs_dim, name)

    # -- the decision -------------------------------------------------------------------------
    def member_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """Obs (1, obs_dim) -> every member's unit action (E, A), in one bmm per layer."""
        x = obs.expand(self.num_members, 1, -1)
        last = len(self.actor_weights) - 1
        for index, (weight, bias) in enumerate(zip(self.actor_weights, self.actor_biases)):
            x = torch.baddbmm(bias, x, weight)
            x = torch.tanh(x) if index == last else torch.relu(x)
        return x[:, 0]

    def judge(self, obs: torch.Tensor, candidates: torch.Tensor):
        """
        Score C candidates (C, A) at obs (1, obs_dim).

        -> (score (C,), value (C,): mean CVaR or mean clipped Q, epistemic std over all
        critics (C,), aleatoric spread (C,)).
        """
        count = candidates.shape[0]
        x = torch.cat([obs.expand(count, -1), candidates], dim=-1)
        last = len(self.judge_weights) - 1
        for index, (weight, bias) in enumerate(zip(self.judge_weights, self.judge_biases)):
            x = torch.matmul(x, weight) + bias           # (C, in) broadcast over the K critics
            if index != last:
                x = torch.relu(x)
        if self.judge_kind == 'cvar':                     # x: (K, C, N) quantiles
            cvar = x @ self.cvar_w                        # (K, C)
            value = cvar.mean(dim=0)
            epistemic = (cvar - value).pow(2).mean(dim=0).sqrt()
            centred = x - x.mean(dim=-1, keepdim=True)
            aleatoric = centred.pow(2).mean(dim=-1).sqrt().mean(dim=0)
            return value + self.rule.ucb_lambda * epistemic, value, epistemic, aleatoric
        q = x[..., 0]                                     # (K, C)
        clipped = q.reshape(self.judge_groups, -1, count).min(dim=1).values   # (J, C)
        value = clipped.mean(dim=0)
        epistemic = (q - q.mean(dim=0)).pow(2).mean(dim=0).sqrt()
        return value, value, epistemic, torch.zeros_like(value)

    def forward(self, observation: torch.Tensor):
        """
        Observation (obs_dim,) -> (command, value, epistemic, score, aleatoric, spread, member).

        The exported graph's outputs (export.OUTPUTS, then `member`); member -1 is the
        members' mean. Written without Python branches on values, so it exports to ONNX.
        """
        obs = observation.reshape(1, -1)
        actions = self.member_actions(obs)                                   # (E, A)
        mean = actions.mean(dim=0, keepdim=True)
        spread = (actions - mean).pow(2).mean(dim=0).sqrt().mean()
        candidates = torch.cat([mean, actions])                              # (1 + E, A)
        if not self.has_judges:
            zero = torch.zeros(())
            return (self.scaler.to_vehicle(mean[0]), zero, zero, zero, zero, spread,
                    torch.tensor(-1, dtype=torch.int64))
        score, value, epistemic, aleatoric = self.judge(obs, candidates)
        best_member = torch.argmax(score[1:]) + 1
        rule = self.rule
        if rule.name == 'mean':
            chosen = torch.tensor(0, dtype=torch.int64)
        elif rule.name == 'judged':
            chosen = best_member
        else:
            judging = spread > rule.gate
            better = score[best_member] > score[0] + rule.margin
            chosen = torch.where(judging & better, best_member, torch.zeros_like(best_member))
        return (self.scaler.to_vehicle(candidates[chosen]), value[chosen], epistemic[chosen],
                score[chosen], aleatoric[chosen], spread, chosen - 1)

    @torch.no_grad()
    def act(self, obs, explore: bool = False, **overrides) -> Tuple[np.ndarray,
                                                                    DecisionDiagnostics]:
        """Return the crowd's command and what it knew (module docstring); deployed only."""
        if explore:
            raise ValueError('a crowd flies deployed only: it does not explore')
        if overrides:
            raise ValueError(f'a crowd takes no decision settings ({", ".join(overrides)}): '
                             'its rule travels in its file')
        observation = torch.from_numpy(self.check_obs(obs))
        command, value, epistemic, score, aleatoric, spread, member = self.forward(observation)
        rule = self.rule
        diagnostics = DecisionDiagnostics(
            cvar_mean=float(value), epistemic_std=float(epistemic), ucb_score=float(score),
            aleatoric_spread=float(aleatoric), candidate_spread=float(spread),
            alpha=rule.alpha if self.judge_kind == 'cvar' else 1.0,   # min Q: a mean
            ucb_lambda=rule.ucb_lambda, member_spread=float(spread), member=float(member))
        return command.numpy(), diagnostics

    def decision_graph(self) -> DecisionGraph:
        """Return the whole crowd as one graph: the observation in, no random inputs."""
        return DecisionGraph(self, (torch.zeros(self.obs_dim),), ['observation'], [], {},
                             (MEMBER_OUTPUT,))
