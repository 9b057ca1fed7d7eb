# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Render bench/RESULTS.md from bench/results.json (python bench/report.py regenerates it).

The hand-written analysis (profiles, why a target is missed, optimisation history) lives in
bench/analysis.md and is appended verbatim.
"""

import json
from pathlib import Path
import statistics
import sys

HERE = Path(__file__).resolve().parent
EXPERIMENTS = HERE / 'experiments'


def verdict(value: float, target: float, higher_is_better: bool = True) -> str:
    ok = value >= target if higher_is_better else value <= target
    if ok:
        return 'met'
    miss = (target / value if higher_is_better else value / target) if value else float('inf')
    return f'**missed** ({miss:.2f}x short)'


def made_on(rec: dict) -> str:
    """Say when, at which commit and on which CPU a record was measured."""
    machine = rec['machine']
    return f"{machine['date']}, {machine['git_commit']}, {machine['cpu']}"


def records_section(paths) -> list:
    """Tabulate the optimisation experiments' records (bench/experiments/records/)."""
    records = [json.loads(path.read_text()) for path in paths]
    rows = []
    for rec in records:
        when = f"{rec['machine']['date']}, {rec['machine']['git_commit']}"
        if rec['kind'] == 'ab_update':
            rows.append(f"| {rec['label']} | `ab_update.py` {rec.get('algorithm', 'ua2mdc')}, "
                        f"{rec['threads']} thread(s), "
                        f"{len(rec['rounds']['old'])} alternating rounds; settings "
                        f"{rec['old_settings']} / {rec['new_settings']} | "
                        f"{rec['before_ms']:.2f} ms | {rec['after_ms']:.2f} ms | "
                        f"{rec['speedup']:.2f}x | {when} |")
        elif rec['kind'] == 'denormals':
            state = rec['optimizer_state']
            rows.append(f"| denormals flushed, update from a 1000-episode run's state "
                        f"({state['denormal']:,} of {state['values']:,} Adam values denormal) | "
                        f'`denormals.py`, 1 thread, alternating fresh processes | '
                        f"{rec['keep']['update_ms']:.2f} ms | {rec['flush']['update_ms']:.2f} ms "
                        f"| {rec['update_speedup']:.2f}x | {when} |")
    out = []
    for rec in (r for r in records if r['kind'] == 'profile'):
        out += [f"## Profile of one {rec['algorithm']} update (`profile_update.py`, "
                f"torch.profiler, 1 thread, {rec['updates']} updates; {rec['machine']['date']}, "
                f"{rec['machine']['git_commit']})", '',
                f"Unprofiled update {rec['update_ms_unprofiled']:.2f} ms; under the profiler "
                f"{rec['profiled_ms_per_update']:.2f} ms, of which:", '',
                '| where | ms per update | share |', '|---|---|---|']
        out += [f"| {g} | {v['ms_per_update']:.2f} | {v['share']:.0%} |"
                for g, v in rec['groups'].items()]
        out += ['']
    for rec in (r for r in records if r['kind'] == 'alternatives'):
        out += alternatives_table(rec)
    for rec in (r for r in records if r['kind'] == 'cache_effect'):
        out += [f"## Inside the update against alone (`cache_effect.py`, {rec['algorithm']}, "
                f"{rec['threads']} thread, {rec['updates']} updates; {rec['machine']['date']}, "
                f"{rec['machine']['git_commit']})", '',
                '| piece | calls per update | inside the update ms | alone, warm ms | '
                'inside / alone |', '|---|---|---|---|---|']
        out += [f"| {name} | {row['calls_per_update']:g} | {row['inside_update_ms']:.3f} | "
                f"{row['alone_ms']:.3f} | {row['inside_over_alone']:.2f} |"
                for name, row in rec['rows'].items()]
        out += ['']
    for rec in (r for r in records if r['kind'] == 'population_update'):
        out += [f"## A population's update batched (`population_update.py`, {rec['agents']} "
                f"UA2-MDC agents; {rec['machine']['date']}, {rec['machine']['git_commit']})",
                '', "The agents' updates through torch.func.vmap on stacked parameters against "
                'their own updates one after another; after one update from the same '
                'batches and noise the parameters differ by at most '
                f"{rec['largest_parameter_difference']:.1e}.", '',
                '| threads | one after another ms | batched ms | speedup |', '|---|---|---|---|']
        out += [f"| {threads} | {row['one_after_another_ms']:.1f} | {row['batched_ms']:.1f} | "
                f"{row['speedup']:.2f}x |" for threads, row in rec['threads'].items()]
        out += ['']
    for rec in (r for r in records if r['kind'] == 'learner_alone'):
        out += ['## Updates in the learner process against the calling process '
                f"(`learner_alone.py`, UA2-MDC, 1 thread, {rec['seconds']:g} s a way; "
                f'{made_on(rec)})', '',
                'A `Learner` doing only updates (never idle, no ROS), in this process and in '
                'a learner process started as trainer_node starts it; the rounds alternate.', '',
                '| round | in-process updates/s | learner process updates/s | ratio |',
                '|---|---|---|---|']
        out += [f"| {k} | {row['in_process']:.1f} | {row['process']:.1f} | "
                f"{row['ratio']:.2f} |" for k, row in enumerate(rec['rounds'], 1)]
        out += ['', f"Median ratio {rec['median_ratio']:.2f}.", '']
    for rec in (r for r in records if r['kind'] == 'lockstep_flight'):
        spin = rec['spin_once_us']
        out += ["## A lock-step flight with and without rclpy's event handlers "
                f"(`lockstep_flight.py`, {rec['seconds']:g} s a way; {made_on(rec)})", '',
                'sim_bridge, a deployed UA2-MDC policy_node and a monitor, lock-step (a '
                "validation's flight); `watched`: our nodes as shipped (WatchedNode), "
                "`defaults`: each endpoint with rclpy's two QoS event handlers. One spin_once of "
                f"an idle node of our size: watched {spin['watched']:.0f} us, defaults "
                f"{spin['defaults']:.0f} us.", '',
                '| round | watched steps/s | defaults steps/s | ratio | in-process steps/s | '
                'watched / in-process |', '|---|---|---|---|---|---|']
        out += [f"| {k} | {row['watched']:.1f} | {row['defaults']:.1f} | {row['ratio']:.2f} | "
                f"{row.get('in_process', float('nan')):.1f} | "
                f"{row.get('over_in_process', float('nan')):.2f} |"
                for k, row in enumerate(rec['rounds'], 1)]
        out += ['', f"Median ratio {rec['median_ratio']:.2f}; through ROS over in-process "
                f"{rec.get('median_over_in_process', float('nan')):.2f}.", '']
    for rec in (r for r in records if r['kind'] == 'lockstep_executor'):
        out += ['## A lock-step flight in the EventsExecutor and in the SingleThreadedExecutor '
                f"(`lockstep_flight.py --compare executors`, {rec['seconds']:g} s a way; "
                f'{made_on(rec)})', '',
                'sim_bridge, a deployed UA2-MDC policy_node and a monitor, lock-step (a '
                "validation's flight); `events`: our nodes as shipped, in rclpy's "
                'EventsExecutor (`node_executor`); `single`: the same nodes in the '
                'SingleThreadedExecutor.', '',
                '| round | events steps/s | single steps/s | ratio | in-process steps/s | '
                'events / in-process |', '|---|---|---|---|---|---|']
        out += [f"| {k} | {row['events']:.1f} | {row['single']:.1f} | {row['ratio']:.2f} | "
                f"{row['in_process']:.1f} | {row['over_in_process']:.2f} |"
                for k, row in enumerate(rec['rounds'], 1)]
        out += ['', f"Median ratio {rec['median_ratio']:.2f}; through ROS over in-process "
                f"{rec['median_over_in_process']:.2f}.", '']
    if not rows:
        return out
    return out + [
        '## Before / after records (side by side on this machine)', '',
        'One row per before/after record in `records/`.', '',
        '| change | measured with | before | after | speedup | when, commit |',
        '|---|---|---|---|---|---|'] + rows + ['']


ALTERNATIVES = {
    'critic_backward': ('hand-written backward for the critic ensemble (one autograd.Function '
                        'over one flat parameter) vs autograd through the module', 'critic step '
                        '(forward, loss, backward, Adam), 2x256, batch 128'),
    'critic_backward_tiny': ('the same, at tiny sizes (only per-op overhead left)',
                             'critic step, 2x8, batch 4'),
    'flat_adam': ('fused Adam over one flat parameter (with the copy gathering the per-layer '
                  'gradients) vs over the per-layer tensors', "the critic's optimiser step"),
    'compiled_actor_loss': ('torch.compile of the actor loss (noisy actor, critics, CVaR) vs '
                            'eager', 'actor loss forward and backward'),
    'compiled_target': ('torch.compile of the no-grad target path vs eager',
                        "target actor, target critics, r + gamma (1 - d) Z'"),
}


def alternatives_table(rec: dict) -> list:
    """Tabulate what was tried and not adopted (experiments/alternatives.py)."""
    out = [f"## Tried and not adopted (`alternatives.py`, {rec['threads']} thread, "
           f"{rec['machine']['date']}, {rec['machine']['git_commit']})", '',
           'Each pair timed in one process, alternating rounds; a ratio above 1 means the '
           'alternative is slower.', '',
           '| alternative | timed | adopted ms | alternative ms | alternative / adopted |',
           '|---|---|---|---|---|']
    for name, row in rec['rows'].items():
        what, timed = ALTERNATIVES.get(name, (name, ''))
        out.append(f"| {what} | {timed} | {row['adopted_ms']:.3f} | {row['alternative_ms']:.3f} "
                   f"| {row['alternative_over_adopted']:.2f} |")
    return out + ['']


def crowd_section(c: dict) -> list:
    """Section 3c: a crowd's decision beside the single policy's (bench/crowd.py)."""
    m = c['machine']
    out = ['', '## 3c. A crowd of policies as one decision', '',
           provenance('crowd.py', m, m['cpu']) + ': PolicyRuntime.decide, deployed, the same '
           'observations in alternating rounds, 1 thread. Target (3-4 members, 10 critics): '
           'p99 <= 2 ms.', '', '| decider | members | parameters | p50 ms | p99 ms | target |',
           '|---|---|---|---|---|---|']
    for label, d in c['decision'].items():
        target = verdict(d['p99_ms'], 2.0, False) if d['members'] in (3, 4) else ''
        out.append(f"| {label} | {d['members'] or '-'} | {d['parameters']:,} | "
                   f"{d['p50_ms']:.3f} | {d['p99_ms']:.3f} | {target} |")
    out += ['', 'Over ROS, a real policy_node at 50 Hz (round trips from a probe vehicle; p99: '
            'the worst of the alternating runs). Target: p99 <= 5 ms.', '',
            '| policy | round trip p50 ms | p99 ms | in-node p99 ms | target |',
            '|---|---|---|---|---|']
    for label, d in c['ros_loop_50hz'].items():
        out.append(f"| {label} | {d['p50_ms']:.2f} | {d['p99_ms']:.2f} | "
                   f"{d['in_node_p99_ms']:.2f} | {verdict(d['p99_ms'], 5.0, False)} |")
    return out


def precision_section(c: dict) -> list:
    """Section 2b: bf16 against fp32 training (bench/precision.py)."""
    m = c['machine']
    native = ', '.join(c['native_bf16_flags']) or 'none: bf16 is emulated here'
    out = ['', '## 2b. Training precision: bf16 against fp32', '',
           provenance('precision.py', m, m['cpu']) + f': native bf16 flags: {native}; '
           f"`--precision auto` picks {c['auto_picks']} ({c['auto_reason']}). Medians of "
           f"{c['rounds']} alternating rounds ({c['updates_timed']['fp32']} fp32 / "
           f"{c['updates_timed']['bf16']} bf16 updates, {c['steps_timed']['fp32']} / "
           f"{c['steps_timed']['bf16']} env steps a round). Goals, on a CPU with native bf16: "
           'UA2-MDC >= 0.7x SB3 TD3 steps/s, the bf16 update within 1.5x its floor.', '',
           '| threads | agent | precision | update ms | floor ms | update / floor | env steps/s '
           '| / SB3 TD3 |', '|---|---|---|---|---|---|---|---|']
    for threads, t in c['threads'].items():
        for key, update in t['update_ms'].items():
            agent, precision = key.split('/')
            floor = t['floor'][precision] if agent == 'ua2mdc' else None
            floor_cells = (f"{floor['floor_ms']:.2f} | {floor['update_over_floor']:.2f}"
                           if floor else '- | -')
            rounds = [ours / peer for ours, peer in zip(t['steps_per_s_rounds'][key],
                                                        t['steps_per_s_rounds']['sb3_td3'])]
            out.append(f'| {threads} | {agent} | {precision} | {update:.2f} | {floor_cells} | '
                       f"{t['steps_per_s'][key]:.1f} | {t['over_sb3_td3'][key]:.2f} "
                       f'({min(rounds):.2f}-{max(rounds):.2f}) |')
        out.append(f'| {threads} | SB3 TD3 | fp32 | - | - | - | '
                   f"{t['steps_per_s']['sb3_td3']:.1f} | 1.00 |")
    one = c['threads'].get('1', c['threads'].get(1))
    if one:
        ratio, floor = one['over_sb3_td3']['ua2mdc/bf16'], one['floor']['bf16']
        out += ['', '/ SB3 TD3: the ratio of the median steps/s, and in brackets the range of '
                "the rounds' ratios (each round times ours and the peer back to back). With "
                f'one thread, UA2-MDC in bf16 runs at {ratio:.2f}x SB3 TD3 (goal 0.7x: '
                f"{verdict(ratio, 0.7)}), its update at {floor['update_over_floor']:.2f}x its "
                f"floor (goal 1.5x: {verdict(floor['update_over_floor'], 1.5, False)})."]
    return out


def weights_flood_section(c: dict) -> list:
    """Section 4f: genuine weights through a flood of forged ones (bench/weights_flood.py)."""
    m = c['machine']
    out = ['', '## 4f. Genuine weights through a flood of forged ones', '',
           provenance('weights_flood.py', m, m['cpu']) + ': a real policy_node following a '
           f"trainer; genuine {c['weights_bytes'] / 1e6:.1f} MB shipments every "
           f"{c['ship_every_s']:g} s for {c['seconds_per_rate']:g} s per rate while forged "
           'weights (a random signature, 1 kB) arrive; 50 Hz observations. Goal: >= 95 % of '
           'the shipments flown within 1 s at every rate.', '',
           '| forged / s (asked) | forged / s (sent) | shipments flown within 1 s | delay p50 / '
           'max ms | refusals counted | round trip p50 / p99 ms | goal |',
           '|---|---|---|---|---|---|---|']
    for row in c['rates']:
        delay = ('-' if row['delay_ms_p50'] is None else
                 f"{row['delay_ms_p50']:.0f} / {row['delay_ms_max']:.0f}")
        trips = ('-' if row['round_trip_ms_p50'] is None else
                 f"{row['round_trip_ms_p50']:.2f} / {row['round_trip_ms_p99']:.2f}")
        out.append(f"| {row['forged_per_s']:g} | {row['forged_rate_achieved']:.0f} | "
                   f"{row['flown_within_1s']} of {row['shipments']} | {delay} | "
                   f"{row['policy_refusals_counted']:,} of {row['forged_sent']:,} | {trips} | "
                   f"{verdict(row['flown_fraction'], 0.95)} |")
    return out


def in_node(round_trips: dict) -> str:
    """Return the part of a round trip spent inside policy_node, where the run measured it."""
    node = round_trips.get('in_node')
    if not node:
        return ''
    return (f" (inside policy_node, last {node['in_node_samples']:.0f}: p50 "
            f"{node['in_node_ms_p50']:.2f} / p99 {node['in_node_ms_p99']:.2f} ms)")


def provenance(script: str, machine: dict, *details: str) -> str:
    """Return how a section's numbers were made: `bench/<script>` (date, commit, details)."""
    return (f"`bench/{script}` ({machine['date']}, commit {machine['git_commit']}"
            + ''.join(f', {detail}' for detail in details) + ')')


def population_section(p: dict) -> list:
    """Section 4d: five seeds as one population against five single runs."""
    pm, seeds = p['machine'], len(p['seeds'])
    reference = p['rows']['one_after_another']
    one_seed = reference['wall_s'] / seeds   # the mean seed, alone
    out = ['', '## 4d. A five-seed sweep: one population against single runs', '',
           provenance('population.py', pm, pm['cpu']) + ': '
           f"UA2-MDC seeds {', '.join(map(str, p['seeds']))}, {p['episodes_per_seed']} "
           'episodes each, every way from fresh processes (start-up included). A seed of a '
           'population is that seed trained alone, bit for bit, so every way flies the same '
           "episodes with 1 torch thread (2 threads sum in another order, so that way's "
           "wall time is scaled to the same number of steps). One seed's wall time: a fifth "
           'of the five single runs one after another.', '',
           "| way | wall s | env steps/s | wall / one seed's (target <= 2) | |",
           '|---|---|---|---|---|']
    names = {'one_after_another': f'{seeds} single runs, one after another',
             'two_at_a_time': f'{seeds} single runs, 2 at a time (1 thread each)',
             'population_1_thread': f'one population of {seeds} (`train --seeds`, 1 thread)',
             'population_2_threads': f'one population of {seeds} (2 threads)'}
    for name, row in p['rows'].items():
        walls = row['wall_s'] * reference['steps'] / row['steps'] / one_seed
        out.append(f"| {names[name]} | {row['wall_s']:.1f} | "
                   f"{row['steps'] / row['wall_s']:.1f} | {walls:.2f} | "
                   f"{'(the unit)' if row is reference else verdict(walls, 2.0, False)} |")
    batched = sorted(EXPERIMENTS.glob('records/*population_update.json'))
    if batched:
        rec = json.loads(batched[-1].read_text())
        speedups = ' and '.join(f"{row['speedup']:.2f}x ({threads} thread(s))"
                                for threads, row in rec['threads'].items())
        out += ['', f"A population's agents learn one after another. Batching their updates "
                f"(`bench/experiments/population_update.py`, {rec['agents']} agents, "
                f"{rec['machine']['date']}, {rec['machine']['cpu']}) was timed at {speedups} "
                'against one after another: not worth its code, so not adopted.']
    return out


def both_in(section: dict) -> str:
    """Return the words for the precision both sides of a ROS training bench trained in."""
    return f", both sides in {section['precision']}"


def ros_rounds_table(rounds: list) -> list:
    """Return the table of bench/ros_training.py's alternating rounds (sections 4a and 4g)."""
    lines = ['| round | in-process steps/s | ROS updates/s | ratio | learner idle |',
             '|---|---|---|---|---|']
    for i, row in enumerate(rounds, 1):
        idle = row['ros'].get('learner_idle_fraction')
        lines.append(f"| {i} | {row['in_process_steps_per_s']:.1f} | "
                     f"{row['ros']['updates_per_s']:.1f} | {row['ratio']:.2f} | "
                     f"{'-' if idle is None else f'{idle:.0%}'} |")
    return lines


def render(r: dict) -> str:
    m = r['machine']
    out = ['# Benchmarks', '',
           f"Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, torch {m['torch']}, "
           f"OMP_NUM_THREADS={m['omp_num_threads']}; run {m['date']} at commit "
           f"{m['git_commit']}. Regenerate: `python bench/run_all.py` (numbers), "
           '`python bench/report.py` (this file from `bench/results.json`).', '']
    gauge = r.get('machine_gauge_gflops')
    if gauge:
        out += [f"Machine speed gauge (the critics' hidden-layer matmul alone, 1 thread): "
                f"{gauge['start']:.0f} GFLOP/s at the start of the run, {gauge['end']:.0f} at "
                'the end. This virtual machine drifts; a gauge well below the 150-170 of quiet '
                'runs marks a slow spell, during which memory-bound work slows more than '
                'matmuls.', '']
    if r.get('quick'):
        out += ['**Quick smoke run: the numbers below are not measurements to rely on.**', '']
    if 'training' in r:
        out += ['## 1. Training throughput (env steps/s, one update per step, windy Lunar Lander)',
                '', 'Pairs timed back to back, order alternating by round; ratio = median over '
                'rounds of ours / peer in the same round.', '',
                '| threads | ours | peer | ours steps/s | peer steps/s | ratio | target | |',
                '|---|---|---|---|---|---|---|---|']
        targets = {'ua2mdc/sb3_td3': 1.0, 'ua2mdc/sb3_tqc': 5.0, 'td3/sb3_td3': 1.5,
                   'ddpg/sb3_ddpg': 1.5}
        for threads, pairs in r['training'].items():
            for pair, rounds in pairs.items():
                ours, peer = pair.split('/')
                ratio = statistics.median(a / b for a, b in rounds)
                out.append(f'| {threads} | {ours} | {peer} | '
                           f'{statistics.median(a for a, _ in rounds):.1f} | '
                           f'{statistics.median(b for _, b in rounds):.1f} | {ratio:.2f} | '
                           f'>= {targets[pair]} | {verdict(ratio, targets[pair])} |')
        out.append('')
    out += ['## 2. The floor of one UA2-MDC update', '',
            'Floor: every matmul of one update (recorded from a real update: its shapes, strides '
            'and data) timed alone and summed. The update (median of 300) and the floor are '
            "timed in alternating rounds; the ratio is the median of the rounds' ratios, with "
            'their range. For reference, the FLOPs over the rate of the dominant matmul alone '
            '(bmm 5x128x256 @ 5x256x256) give a second figure, usually lower.', '',
            '| threads | FLOPs / update | matmuls | floor ms (GFLOP/s) | dominant-rate floor ms '
            '(GFLOP/s) | measured ms | measured / floor (rounds) | target <= 2 |',
            '|---|---|---|---|---|---|---|---|']
    for f in r['floor']:
        rounds = [u / fl for u, fl in zip(f['rounds']['update_ms'], f['rounds']['floor_ms'])]
        out.append(f"| {f['threads']} | {f['flops_per_update'] / 1e6:.0f} M | "
                   f"{f['matmul_calls']} | {f['floor_ms']:.2f} ({f['floor_gflops']:.0f}) | "
                   f"{f['dominant_rate_floor_ms']:.2f} ({f['dominant_matmul_gflops']:.0f}) | "
                   f"{f['update_ms']:.2f} | {f['update_over_floor']:.2f} ({len(rounds)} rounds: "
                   f'{min(rounds):.2f}-{max(rounds):.2f}) | '
                   f"{verdict(f['update_over_floor'], 2.0, False)} |")
    peers = r['floor'][0].get('baseline_flops_per_update', {})
    if peers:
        out += ['', 'For comparison, FLOPs per update of our baselines (same counter): ' +
                ', '.join(f'{k.upper()} {v / 1e6:.0f} M' for k, v in peers.items()) +
                f" (UA2-MDC: {r['floor'][0]['flops_per_update'] / 1e6:.0f} M)."]
    if 'precision' in r:
        out += precision_section(r['precision'])
    out += ['', '## 3. Decision latency in-process (M = 5 candidates, 5 critics, CVaR, argmax)',
            '',
            '| threads | mode | p50 ms | p99 ms | target p99 <= 2 ms |', '|---|---|---|---|---|']
    for d in r['decision']:
        for mode in ('explore', 'deploy'):
            out.append(f"| {d['threads']} | {mode} | {d[mode]['p50_ms']:.3f} | "
                       f"{d[mode]['p99_ms']:.3f} | {verdict(d[mode]['p99_ms'], 2.0, False)} |")
    if 'onnx_backend' in r:
        o = r['onnx_backend']
        om = o['machine']
        out += ['', '## 3b. The policy node without PyTorch: torch vs onnx backend', '',
                provenance('onnx_backend.py', om, om['cpu']) + ': '
                'PolicyRuntime.decide with the shipped policy, the .pt (torch) against its '
                'export (onnx, onnxruntime), the same observations in alternating rounds, 1 '
                'thread; resident memory of a real policy_node process after 500 lock-step '
                'observations (median of alternating starts).', '',
                '| backend | explore p50 / p99 ms | deploy p50 / p99 ms | policy_node RSS MB |',
                '|---|---|---|---|']
        for backend in ('torch', 'onnx'):
            d = o['decision'][backend]
            out.append(f"| {backend} | {d['explore']['p50_ms']:.3f} / "
                       f"{d['explore']['p99_ms']:.3f} | {d['deploy']['p50_ms']:.3f} / "
                       f"{d['deploy']['p99_ms']:.3f} | "
                       f"{o['node_memory'][backend]['rss_mb']:.0f} |")
    if 'crowd' in r:
        out += crowd_section(r['crowd'])
    if 'ros' in r:
        ros = r['ros']
        ratio = ros['training']['updates_per_s'] / ros['in_process_ua2mdc_steps_per_s']
        out += ['', '## 4. The ROS loop (separate processes, loopback, Fast DDS)', '',
                '| measurement | p50 | p99 / max | target | |', '|---|---|---|---|---|',
                f"| observation -> command, lock-step at full speed{in_node(ros['lockstep'])} | "
                f"{ros['lockstep']['p50_ms']:.2f} ms | {ros['lockstep']['p99_ms']:.2f} ms | "
                f"p99 <= 5 ms | {verdict(ros['lockstep']['p99_ms'], 5.0, False)} |",
                f"| observation -> command at 50 Hz{in_node(ros['50hz'])} | "
                f"{ros['50hz']['p50_ms']:.2f} ms | "
                f"{ros['50hz']['p99_ms']:.2f} ms | p99 <= 5 ms | "
                f"{verdict(ros['50hz']['p99_ms'], 5.0, False)} |",
                f"| weights ({ros['weights']['bytes'] / 1e6:.1f} MB) trainer -> first decision "
                f"with them | {ros['weights']['ship_to_first_decision_ms_p50']:.1f} ms | "
                f"{ros['weights']['ship_to_first_decision_ms_max']:.1f} ms | <= 100 ms | "
                f"{verdict(ros['weights']['ship_to_first_decision_ms_p50'], 100.0, False)} |",
                '', f'Lock-step training through ROS (sim_bridge paced by the trainer, policy '
                f'exploring, trainer 1 update per transition): '
                f"{ros['training']['updates_per_s']:.1f} training steps/s against "
                f"{ros['in_process_ua2mdc_steps_per_s']:.1f} in-process (1 thread): "
                f'{ratio:.0%} (target >= 70 %: {verdict(ratio, 0.7)}; measured in this full '
                'run, before the learner thread: section 4a is the current measurement).']
    if 'ros_training' in r:
        t = r['ros_training']
        tm = t['machine']
        out += ['', '## 4a. Training through ROS against in-process training', '',
                provenance('ros_training.py', tm, tm['cpu'], f"{tm['cores']} cores") +
                ': one paced lock-step lander, UA2-MDC, one '
                "update per step through the three nodes, against `train`'s loop in-process "
                f'(1 thread){both_in(t)}; the rounds alternate.', '',
                *ros_rounds_table(t['rounds'])]
        sys.path.insert(0, str(EXPERIMENTS))
        from profile_ros_trainer import shares
        share = shares()
        alone = json.loads((EXPERIMENTS / 'records' / '15_learner_alone.json').read_text())
        out += ['', f"Median ratio {t['median_ratio']:.2f} (target >= 1.0: "
                f"{verdict(t['median_ratio'], 1.0)}). The learner runs in a process of its own "
                'and never waits: it is idle for the share of time in the last column (its own '
                '`learner_idle_fraction`), and `bench/experiments/profile_ros_trainer.py` '
                f"(py-spy, committed samples) finds it in its updates in {share['updates']:.0%} "
                f"of its samples, taking transitions in {share['taking transitions in']:.0%}, "
                f"reporting {share['reporting']:.0%}. Its updates alone run as fast in that "
                'process as in the calling process (`experiments/learner_alone.py`: median '
                f"ratio {alone['median_ratio']:.2f} over {len(alone['rounds'])} alternating "
                f"rounds, {alone['machine']['date'][:10]}). What is left is the update itself, "
                'run while the second core hosts the bridge, the policy and the node '
                '(`experiments/records/14_learner_process.md`). A learner thread in the node '
                'gave 0.67x, then 0.83x once the ROS thread woke only when learning moved '
                '(`experiments/records/13_ros_training_progress_wakeups.md`).']
    if 'ros_validation' in r:
        t = r['ros_validation']
        tm = t['machine']
        out += ['', '## 4g. Training through ROS with validation on', '',
                provenance('ros_training.py --validate-every', tm, tm['cpu'],
                           f"{tm['cores']} cores") +
                f": as 4a, both sides validating ({t['validation_episodes']} episodes every "
                f"{t['validate_every']} training episodes: in-process as `train "
                "--validate-every` does, through ROS by the trainer's request to the vehicle)"
                f'{both_in(t)}; training steps per second over windows that hold several '
                'validations.', '',
                *ros_rounds_table(t['rounds'])]
        plain = r['ros_training']
        out += ['', f"Median ratio {t['median_ratio']:.2f} (target >= 0.95: "
                f"{verdict(t['median_ratio'], 0.95)}). Without validation these nodes train at "
                f"{plain['median_ratio']:.2f}x (4a{both_in(plain)})."
                " What is lost is the validation episodes' flight: lock-step through the bridge "
                'and the deployed policy (about 200 steps/s here, '
                '`experiments/lockstep_flight.py`), where in-process validation decides and steps'
                ' in one process at about 650; the learner idles meanwhile (the idle column). '
                'bf16 widens the gap: it shortens the updates on both sides, not the flight, so '
                'the flight is a larger share of the run through ROS (before this bench pinned '
                'the precision, its trainer trained in bf16 against float32 in-process, and this '
                'row read 0.81). Where a step of that flight goes: '
                '`experiments/records/16_lockstep_flight.md`; the bridge and the policy in '
                "rclpy's EventsExecutor fly it 1.17x as fast as in the SingleThreadedExecutor "
                '(median of 4 rounds, `experiments/RECORDS.md`). Letting the learner run ahead of'
                ' its data while a validation flies (at most 1 % of its buffer; measured against '
                'the same code without it, both with that bf16 trainer) did not pay: the cap '
                "binds, and more would change `train`'s learning schedule "
                '(`experiments/records/18_updates_ahead.md`).']
    if 'soak' in r:
        k = r['soak']
        km = k['machine']
        growth = k['rss_mb']['end'] - k['rss_mb']['start']
        out += ['', '## 4b. Soak: 50 Hz with a slow subscriber', '',
                provenance('soak.py', km) + ': '
                f"{k['seconds'] / 60:.0f} min at {k['rate_hz']:.0f} Hz against policy_node, "
                'a second process reading /ua2mdc/uncertainty with a 100 ms callback ('
                + (f"{k['slow_subscriber_callbacks']} callbacks" if k['slow_subscriber_callbacks']
                   is not None else 'its callbacks were not counted in this run') + ').',
                'RSS is sampled every 10 s: ' + ', '.join(
                    f'{mb:.0f}' for _, mb in k['rss_mb']['samples'][:4]) + ' ... ' +
                ', '.join(f'{mb:.0f}' for _, mb in k['rss_mb']['samples'][-2:]) + ' MB.', '',
                '| observations | deadline misses (no command within 20 ms) | round trip p50 / '
                'p99 / max ms | policy_node RSS start / end / max MB |', '|---|---|---|---|',
                f"| {k['observations']:,} | {k['deadline_misses']} "
                f"({k['deadline_misses'] / k['observations']:.2%}) | "
                f"{k['round_trip_ms_p50']:.2f} / {k['round_trip_ms_p99']:.2f} / "
                f"{k['round_trip_ms_max']:.1f} | {k['rss_mb']['start']:.0f} / "
                f"{k['rss_mb']['end']:.0f} / {k['rss_mb']['max']:.0f} "
                f'({growth:+.1f} MB) |']
    if 'vehicles' in r:
        v = r['vehicles']
        vm = v['machine']
        out += ['', '## 4c. Many vehicles, one trainer', '',
                provenance('vehicles.py', vm, vm['cpu']) + ': '
                'N lock-step landers, each with its own policy_node (random TD3 exploration), '
                'one trainer_node (UA2-MDC, 1 update per transition). Paced: the bridges wait '
                'for the trainer (max_unlearned 4, the default); unpaced: they step as fast as '
                'their policies answer. Collected = received + lost (by seq).', '',
                '| vehicles | paced | collected /s | stored /s | lost /s | updates /s | '
                'updates forgone /s | per vehicle /s |', '|---|---|---|---|---|---|---|---|']
        for row in v['rows']:
            out.append(
                f"| {row['vehicles']} | {'yes' if row['paced'] else 'no'} | "
                f"{row['collected_per_s']:.0f} | {row['stored_per_s']:.0f} | "
                f"{row['lost_per_s']:.1f} | {row['updates_per_s']:.0f} | "
                f"{row['updates_forgone_per_s']:.0f} | "
                + ', '.join(f'{x:.0f}' for x in row['per_vehicle_collected_per_s']) + ' |')
        out += ['', 'What limits it: the learner, and the two cores it shares with the '
                'vehicles. Paced, every vehicle waits for its updates, so they share the '
                "learner's update rate (collected = updates per second, split between them), "
                "and that rate falls as each vehicle's two processes take CPU from it. "
                'Unpaced, the vehicles step at their own pace, the trainer stores every '
                'transition (stored = collected, none lost) and its learner, starved of CPU, '
                'falls behind: the owed updates grow (beyond max_updates_owed they are forgone '
                'and counted). Training through ROS should be paced; an unpaced vehicle is '
                'for collecting.']
    if 'population' in r:
        out += population_section(r['population'])
    if 'weights_flood' in r:
        out += weights_flood_section(r['weights_flood'])
    if 'shutdown' in r:
        d = r['shutdown']
        dm = d['machine']
        out += ['', '## 4e. Stopping: SIGINT to exit', '',
                provenance('shutdown.py', dm, dm['cpu'],
                           f"load average {dm['load_average'][0]:.1f}") +
                ': each node stopped by SIGINT while '
                'the trainer learns from a paced lander; each setup through '
                '`python -m ua2mdc_ros.ros.setups` (which stops its nodes as ros2 launch '
                'does).', '',
                '| what | SIGINT to exit s | exit code | checkpoint written |',
                '|---|---|---|---|']
        shown = {True: 'yes', False: 'no', None: '-'}
        out += [f"| {name} | {row['seconds']:.2f} | {row['exit_code']} | "
                f"{shown[row.get('checkpoint_written')]} |" for name, row in d['rows'].items()]
    mem = r['replay_memory']
    out += ['', '## 5. Replay memory', '',
            f"A full buffer of {mem['transitions']:,} transitions (obs, action, reward, next obs, "
            f"terminated, truncated, 5 mask bits): arrays {mem['array_bytes'] / 1e6:.1f} MB, "
            f"resident growth {mem['rss_growth_mb']:.1f} MB (target <= 120 MB: "
            f"{verdict(mem['rss_growth_mb'], 120.0, False)}).", '']
    analysis = HERE / 'analysis.md'
    if analysis.exists():
        out += [analysis.read_text()]
    return '\n'.join(out) + '\n'


def store_section(output: Path, name: str, section: dict) -> None:
    """Put one benchmark's section into results.json at output; RESULTS.md again beside it."""
    results = json.loads(output.read_text()) if output.exists() else {}
    results[name] = section
    output.write_text(json.dumps(results, indent=1) + '\n')
    if 'floor' in results:   # a full run's results: the rest of RESULTS.md is there
        output.with_name('RESULTS.md').write_text(render(results))


def render_records() -> str:
    """Return bench/experiments/RECORDS.md: the optimisation experiments, as they ran."""
    out = ['# Optimisation experiments: the records', '',
           'Rendered by `python bench/report.py` from `records/` (each with its machine and '
           'commit); `README.md` here says what each script measures. History, not the '
           'current results: those are `bench/RESULTS.md`.', '']
    out += records_section(sorted(EXPERIMENTS.glob('records/*.json')))
    history = EXPERIMENTS / 'history.md'
    if history.exists():
        out += [history.read_text()]
    return '\n'.join(out) + '\n'


if __name__ == '__main__':
    results = json.loads((HERE / 'results.json').read_text())
    (HERE / 'RESULTS.md').write_text(render(results))
    (EXPERIMENTS / 'RECORDS.md').write_text(render_records())
    sys.exit(0)
