# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
r"""
Fit a checkpoint's crash alarm on calibration flights and report on flights it never saw.

    python -m ua2mdc_ros.tools.evaluate CKPT --seed 6500 --flight-log DIR/calibration_flights.npz
    python -m ua2mdc_ros.tools.evaluate CKPT --seed 5000 --flight-log DIR/evaluation_flights.npz
    python scripts/fit_alarm.py CKPT --calibration DIR/calibration_flights.npz \\
        --evaluation DIR/evaluation_flights.npz --report DIR [--write]

The calibration flights use the alarm's own seeds
(sim_bridge.episode_seeds.ALARM_CALIBRATION_SEED,
6500 / 6501); the report's flights are others (the evaluation seeds 5000 / 5001). The report
(DIR/report.json, DIR/report.md, DIR/reliability.png, DIR/crash_example.png) gives, per
scenario and at each false-alarm rate, for the fitted model and for the raw-spread baseline (an
alarm when the epistemic spread alone passes a threshold set on the same calibration flights):
the share of crashes warned, and at least 1 s ahead, with Wilson intervals; the median and 10th
percentile of the warning (seconds from the first alarm of a crashed flight to its end,
0 for a crash never warned); the share of non-crash flight time under alarm; a reliability
diagram and the Brier score against a constant predictor. --write stores the calibration (at
the first false-alarm rate) in the checkpoint's metadata, where policy_node and export read it.
"""

import argparse
import json
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the results' statistics

from policies.safety.alarm import (AlarmCalibration, CALIBRATION_KEY, crash_labels,  # noqa: E402
                                   crash_risk, fit_alarm, flight_features, threshold_for)
from report.stats import wilson_interval  # noqa: E402
from ua2mdc_ros.logs.flight_log import join_flight_logs, load_flight_log  # noqa: E402
from ua2mdc_ros.tools.cli import one_line_errors  # noqa: E402

FALSE_ALARM_RATES = (0.01, 0.05, 0.10)
# the designs tried, each (history window in decisions, horizon in s), by two-fold
# cross-validation on the calibration flights alone: the one warning most extreme-wind crashes
# >= 1 s ahead at the first false-alarm rate is fitted on all of them (ties: the earlier one)
DESIGNS = ((25, 2.0), (25, 1.0), (25, 3.0), (50, 2.0), (50, 1.0), (50, 3.0), (100, 2.0),
           (100, 1.0), (100, 3.0))
WARNED_AHEAD_S = 1.0
RELIABILITY_BINS = 10
MIN_BIN_DECISIONS = 200      # bins with fewer decisions are drawn but not judged


def flights_of(log):
    return [(terms, outcome == 'crashed', scenario) for terms, outcome, scenario in log.flights()]


def scores(flights, calibration: AlarmCalibration):
    """Each flight's (model risk, raw epistemic spread, raw member spread) per decision."""
    return [(crash_risk(calibration, flight_features(terms, calibration.window)),
             terms[:, 1].astype(np.float64), terms[:, 3].astype(np.float64))
            for terms, _, _ in flights]


def alarm_outcome(flights, signals, threshold: float, step_hz: float) -> dict:
    """Recall, warning times and false-alarm time of one alarm signal at one threshold."""
    warnings, quiet_on, quiet_total = [], 0, 0
    for (terms, crashed, _), signal in zip(flights, signals):
        on = signal >= threshold
        if crashed:
            first = np.flatnonzero(on)
            warnings.append((len(on) - first[0]) / step_hz if first.size else 0.0)
        else:
            quiet_on += int(on.sum())
            quiet_total += len(on)
    warnings = np.asarray(warnings)
    crashes = len(warnings)
    warned = int((warnings > 0).sum())
    ahead = int((warnings >= WARNED_AHEAD_S).sum())
    return {
        'crashes': crashes, 'warned': warned, 'recall': warned / crashes if crashes else None,
        'recall_interval': list(wilson_interval(warned, crashes)),
        f'warned_{WARNED_AHEAD_S:g}s_ahead': ahead,
        f'recall_{WARNED_AHEAD_S:g}s': ahead / crashes if crashes else None,
        f'recall_{WARNED_AHEAD_S:g}s_interval': list(wilson_interval(ahead, crashes)),
        'median_warning_s': float(np.median(warnings)) if crashes else None,
        'p10_warning_s': float(np.percentile(warnings, 10)) if crashes else None,
        'false_alarm_time': quiet_on / quiet_total if quiet_total else None,
    }


def reliability(flights, risks, calibration: AlarmCalibration, base_rate: float) -> dict:
    horizon = int(round(calibration.horizon_s * calibration.step_hz))
    predicted = np.concatenate(risks)
    observed = np.concatenate([crash_labels(len(t), c, horizon) for t, c, _ in flights])
    edges = np.linspace(0, 1, RELIABILITY_BINS + 1)
    which = np.clip(np.digitize(predicted, edges) - 1, 0, RELIABILITY_BINS - 1)
    bins = []
    for b in range(RELIABILITY_BINS):
        members = which == b
        if members.any():
            bins.append({'low': edges[b], 'high': edges[b + 1], 'decisions': int(members.sum()),
                         'predicted': float(predicted[members].mean()),
                         'observed': float(observed[members].mean())})
    judged = [abs(b['predicted'] - b['observed']) for b in bins
              if b['decisions'] >= MIN_BIN_DECISIONS]
    return {'bins': bins, 'max_gap_judged_bins': max(judged) if judged else None,
            'brier': float(np.mean((predicted - observed) ** 2)),
            'brier_constant': float(np.mean((base_rate - observed) ** 2)),
            'base_rate_calibration': base_rate}


def cross_validated_designs(flights, step_hz: float) -> list:
    """Each design's extreme-wind warnings on the calibration flights, by two-fold CV."""
    rate = FALSE_ALARM_RATES[0]
    folds = [flights[0::2], flights[1::2]]
    rows = []
    for window, horizon_s in DESIGNS:
        ahead = crashes = 0
        warnings = []
        for held_out in (0, 1):
            fitted = fit_alarm([(t, c) for t, c, _ in folds[1 - held_out]], step_hz, 'a fold',
                               window, horizon_s, rate)
            extreme = [f for f in folds[held_out] if f[2] == 'extreme'] or folds[held_out]
            signals = [signal[0] for signal in scores(extreme, fitted)]
            row = alarm_outcome(extreme, signals, fitted.threshold, step_hz)
            ahead += row[f'warned_{WARNED_AHEAD_S:g}s_ahead']
            crashes += row['crashes']
            warnings.append(row['median_warning_s'] or 0.0)
        rows.append({'window': window, 'horizon_s': horizon_s, 'crashes': crashes,
                     f'warned_{WARNED_AHEAD_S:g}s_ahead': ahead,
                     'median_warning_s_of_folds': float(np.mean(warnings))})
    return rows


def report(checkpoint: str, calibration_log, evaluation_log) -> tuple:
    calibration_flights = flights_of(calibration_log)
    crashed = sum(c for _, c, _ in calibration_flights)
    scenarios = sorted(set(calibration_log.scenarios.tolist()))
    designs = cross_validated_designs(calibration_flights, calibration_log.step_hz)
    key = f'warned_{WARNED_AHEAD_S:g}s_ahead'
    chosen = max(designs, key=lambda d: d[key])   # the first of the best: ties keep order
    fitted_on = (f'{len(calibration_flights)} calibration flights ({", ".join(scenarios)} wind, '
                 f'{crashed} crashes) of {Path(checkpoint).name}')
    calibration = fit_alarm([(t, c) for t, c, _ in calibration_flights],
                            calibration_log.step_hz, fitted_on, chosen['window'],
                            chosen['horizon_s'], false_alarm_rate=FALSE_ALARM_RATES[0])
    calibration_scores = scores(calibration_flights, calibration)
    quiet = [np.concatenate([signal[i] for (_, c, _), signal in
                             zip(calibration_flights, calibration_scores) if not c])
             for i in range(3)]
    # the baselines: one raw signal over a threshold set the same way; a crowd's also its
    # members' spread (the question: does their disagreement warn earlier than the critics'?)
    signal_names = ['model', 'raw_spread'] + (['raw_member_spread'] if np.any(quiet[2])
                                              else [])
    thresholds = {rate: {name: threshold_for(quiet[i], rate)
                         for i, name in enumerate(signal_names)}
                  for rate in FALSE_ALARM_RATES}
    horizon = int(round(calibration.horizon_s * calibration.step_hz))
    base_rate = float(np.mean(np.concatenate(
        [crash_labels(len(t), c, horizon) for t, c, _ in calibration_flights])))
    result = {'checkpoint': checkpoint, 'calibration': calibration.to_dict(),
              'designs_cross_validated': designs,
              'thresholds': {f'{r:g}': t for r, t in thresholds.items()},
              'evaluation_flights': int(len(evaluation_log.lengths)), 'scenarios': {}}
    for scenario in sorted(set(evaluation_log.scenarios.tolist())):
        flights = flights_of(evaluation_log.only(scenario))
        signals = scores(flights, calibration)
        rows = {}
        for rate, threshold in thresholds.items():
            rows[f'{rate:g}'] = {
                name: alarm_outcome(flights, [signal[i] for signal in signals],
                                    threshold[name], evaluation_log.step_hz)
                for i, name in enumerate(signal_names)}
        result['scenarios'][scenario] = {
            'flights': len(flights), 'alarm': rows,
            'reliability': reliability(flights, [signal[0] for signal in signals],
                                       calibration, base_rate)}
    everything = flights_of(evaluation_log)
    result['reliability'] = reliability(everything, [signal[0] for signal in
                                                     scores(everything, calibration)],
                                        calibration, base_rate)
    return calibration, result


def raw_signals_report(checkpoint: str, calibration_log, evaluation_log, why: str) -> dict:
    """
    Report the raw signals alone, where the calibration flights cannot fit a model (`why`).

    Each raw signal (the critics' epistemic spread; a crowd's members' spread) alarms above the
    threshold set on the calibration's crash-free flights at each false-alarm rate; reported on
    the evaluation flights as report() does. Nothing is stored in the checkpoint.
    """
    calibration_flights = flights_of(calibration_log)
    crashes = sum(c for _, c, _ in calibration_flights)
    columns = {'raw_spread': 1, 'raw_member_spread': 3}
    quiet = {name: np.concatenate([t[:, i] for t, c, _ in calibration_flights if not c])
             for name, i in columns.items()}
    names = [n for n in columns if np.any(quiet[n])]
    thresholds = {rate: {n: threshold_for(quiet[n].astype(np.float64), rate) for n in names}
                  for rate in FALSE_ALARM_RATES}
    result = {'checkpoint': checkpoint, 'calibration': None,
              'not_fitted': f'{crashes} crashes in {len(calibration_flights)} calibration '
                            f'flights, too few to fit and cross-validate a model ({why})',
              'thresholds': {f'{r:g}': t for r, t in thresholds.items()},
              'evaluation_flights': int(len(evaluation_log.lengths)), 'scenarios': {}}
    for scenario in sorted(set(evaluation_log.scenarios.tolist())):
        flights = flights_of(evaluation_log.only(scenario))
        result['scenarios'][scenario] = {'flights': len(flights), 'alarm': {
            f'{rate:g}': {n: alarm_outcome(flights, [t[:, columns[n]].astype(np.float64)
                                                     for t, _, _ in flights],
                                           threshold[n], evaluation_log.step_hz)
                          for n in names}
            for rate, threshold in thresholds.items()}}
    return result


def alarm_rows(result: dict) -> list:
    """Return the report's table of each alarm signal per scenario and false-alarm rate."""
    lines = ['| scenario | false-alarm rate | alarm | crashes | warned | warned >= 1 s '
             '[95 % CI] | median warning (s) | 10th pct (s) | non-crash time under alarm |',
             '|---|---|---|---|---|---|---|---|---|']
    for scenario, rows in result['scenarios'].items():
        for rate, pair in rows['alarm'].items():
            for name, row in pair.items():
                if not row['crashes']:
                    continue
                low, high = row['recall_1s_interval']
                lines.append(
                    f"| {scenario} | {float(rate):.0%} | {name.replace('_', ' ')} | "
                    f"{row['crashes']} | {row['recall']:.0%} | {row['recall_1s']:.0%} "
                    f"[{max(low, 0.0):.0%}, {high:.0%}] | {row['median_warning_s']:.2f} | "
                    f"{row['p10_warning_s']:.2f} | {row['false_alarm_time']:.1%} |")
    return lines


def markdown_raw(result: dict) -> str:
    """Return report.md of a raw-signals report (raw_signals_report)."""
    return '\n'.join([f"# Crash alarm of `{Path(result['checkpoint']).name}`: not fitted", '',
                      'Generated by `scripts/fit_alarm.py` from the flight logs beside it.', '',
                      f"No alarm model: {result['not_fitted']}. The raw signals alone, each "
                      "with its threshold set on the calibration's crash-free flights, on "
                      f"{result['evaluation_flights']} flights they never saw:", '',
                      *alarm_rows(result)]) + '\n'


def markdown(result: dict) -> str:
    c = result['calibration']
    lines = [f"# Crash alarm of `{Path(result['checkpoint']).name}`", '',
             'Generated by `scripts/fit_alarm.py` from the flight logs beside it.', '',
             f"Fitted on {c['fitted_on']}; crash_risk is the probability of a crash within "
             f"{c['horizon_s']:g} s; the alarm is stored at {c['false_alarm_rate']:.0%} of "
             f"calibration non-crash flight time (risk >= {c['threshold']:.3f}). Reported on "
             f"{result['evaluation_flights']} flights the fit never saw.", '',
             f"The design (history window {c['window']} decisions, horizon {c['horizon_s']:g} s) "
             'was chosen among these by two-fold cross-validation on the calibration flights '
             'alone (extreme-wind crashes warned >= 1 s ahead at the first false-alarm rate):', '',
             '| window | horizon (s) | crashes | warned >= 1 s | median warning (s), mean of '
             'the two folds |', '|---|---|---|---|---|',
             *(f"| {d['window']} | {d['horizon_s']:g} | {d['crashes']} | "
               f"{d['warned_1s_ahead']} | {d['median_warning_s_of_folds']:.2f} |"
               for d in result['designs_cross_validated']), '',
             *alarm_rows(result)]
    lines += ['', '| scenario | Brier | Brier of a constant | largest reliability gap '
              f'(bins of >= {MIN_BIN_DECISIONS} decisions) |', '|---|---|---|---|']
    for scenario, rows in [*result['scenarios'].items(), ('both', {'reliability':
                                                                   result['reliability']})]:
        r = rows['reliability']
        gap = '-' if r['max_gap_judged_bins'] is None else f"{r['max_gap_judged_bins']:.3f}"
        lines.append(f"| {scenario} | {r['brier']:.4f} | {r['brier_constant']:.4f} | {gap} |")
    return '\n'.join(lines) + '\n'


def plots(result: dict, calibration: AlarmCalibration, evaluation_log, folder: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axis = plt.subplots(figsize=(5, 5))
    axis.plot([0, 1], [0, 1], color='grey', linestyle=':', label='perfectly calibrated')
    for scenario, rows in result['scenarios'].items():
        bins = rows['reliability']['bins']
        axis.plot([b['predicted'] for b in bins], [b['observed'] for b in bins], marker='o',
                  label=f'{scenario} wind')
    axis.set_xlabel(f'predicted crash_risk (crash within {calibration.horizon_s:g} s)')
    axis.set_ylabel('observed share of decisions followed by a crash')
    axis.set_title('Reliability on unseen flights')
    axis.legend()
    figure.tight_layout()
    figure.savefig(folder / 'reliability.png', dpi=110)
    plt.close(figure)
    extreme = evaluation_log.only('extreme') if 'extreme' in result['scenarios'] \
        else evaluation_log
    crash = next(((t, s) for t, o, s in extreme.flights() if o == 'crashed'), None)
    if crash is None:
        return
    terms, scenario = crash
    seconds = (np.arange(len(terms)) - len(terms)) / calibration.step_hz
    risk = crash_risk(calibration, flight_features(terms, calibration.window))
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(seconds, risk, label='crash_risk')
    top.axhline(calibration.threshold, color='red', linestyle='--', label='alarm threshold')
    top.fill_between(seconds, 0, 1, where=risk >= calibration.threshold, color='red',
                     alpha=0.15, label='alarm on')
    top.set_ylim(0, 1)
    top.set_ylabel('crash_risk')
    top.legend(loc='upper left')
    bottom.plot(seconds, terms[:, 1], color='tab:purple')
    bottom.set_ylabel('epistemic spread')
    bottom.set_xlabel('seconds before the crash')
    top.set_title(f'The first {scenario}-wind crash of the unseen flights')
    figure.tight_layout()
    figure.savefig(folder / 'crash_example.png', dpi=110)
    plt.close(figure)


@one_line_errors('fit_alarm')
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('checkpoint')
    parser.add_argument('--calibration', type=Path, nargs='+', required=True)
    parser.add_argument('--evaluation', type=Path, nargs='+', required=True)
    parser.add_argument('--report', type=Path, required=True, help='folder for the report')
    parser.add_argument('--write', action='store_true',
                        help="store the calibration in the checkpoint's metadata")
    args = parser.parse_args(argv)
    calibration_log = join_flight_logs(load_flight_log(p) for p in args.calibration)
    evaluation_log = join_flight_logs(load_flight_log(p) for p in args.evaluation)
    args.report.mkdir(parents=True, exist_ok=True)
    try:
        calibration, result = report(args.checkpoint, calibration_log, evaluation_log)
    except ValueError as error:   # too few crashes: a fold (or all) has none
        result = raw_signals_report(args.checkpoint, calibration_log, evaluation_log,
                                    str(error).removeprefix('fit_alarm: '))
        (args.report / 'report.json').write_text(json.dumps(result, indent=1) + '\n')
        (args.report / 'report.md').write_text(markdown_raw(result))
        print(markdown_raw(result))
        print(f"fit_alarm: no alarm fitted ({result['not_fitted']})"
              + ('; nothing written to the checkpoint' if args.write else ''))
        return 0
    (args.report / 'report.json').write_text(json.dumps(result, indent=1) + '\n')
    (args.report / 'report.md').write_text(markdown(result))
    plots(result, calibration, evaluation_log, args.report)
    print(markdown(result))
    if args.write:
        from policies.files.checkpoint import atomic_write_bytes, from_bytes, read_checkpoint
        from policies.files.checkpoint import to_bytes
        checkpoint = read_checkpoint(args.checkpoint)     # a checkpoint or a crowd file
        checkpoint['metadata'] = {**checkpoint.get('metadata', {}),
                                  CALIBRATION_KEY: calibration.to_dict()}
        data = to_bytes(checkpoint)
        from_bytes(data)                                  # read back as policy_node will
        atomic_write_bytes(args.checkpoint, data)
        print(f'fit_alarm: calibration written to {args.checkpoint}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
