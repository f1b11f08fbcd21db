"""``report BAG``: figures (PNG, PDF) and metrics (Markdown, JSON) of a recorded experiment.

A bag whose recorder was killed (no metadata.yaml) is first recovered in place up to
its last complete chunk. ``report --compare BAG BAG ...``: the same experiment run
under several controllers, side by side (a table and an overlay figure).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from pamplate_sim.randomize import SEED_KEY

from pamplate_bringup import analysis
from pamplate_bringup.bag_reader import read_bag
from pamplate_bringup.bag_writer import is_complete, recover
from pamplate_bringup.figures import plate_size_from, write_figures, write_overlay


class ReportError(Exception):
    pass


@dataclass(frozen=True)
class Written:
    markdown: Path
    json: Path
    figures: Path
    metrics: dict


def _fmt(value, scale: float = 1.0, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{value * scale:.{digits}f}"


def markdown(metrics: dict, bag: Path) -> str:
    lines = [f"# Experiment report: `{bag}`", "",
             f"Ball position from `{metrics['position_source']}`; {metrics['duration_s']:.1f} s recorded.", "",
             "![overview](figures/overview.png)", ""]
    lines += _plant_lines(metrics.get("plant"))
    s = metrics["settling"]
    if s:
        band = metrics["options"]["settle_band"]
        lines += ["## Stabilization", "", "| metric | value |", "| --- | --- |",
                  f"| phase | from {s['start_s']:.2f} s ({s['cause']}) |",
                  f"| initial deviation | {_fmt(s['initial_deviation_m'], 1e3)} mm |",
                  f"| settling time (to {band * 1e3:g} mm) | "
                  f"{_fmt(s['settling_time_s'], 1, 2) + ' s' if s['settled'] else 'did not settle'} |",
                  f"| overshoot | {_fmt(s['overshoot_m'], 1e3)} mm ({_fmt(s['overshoot_percent'])} %) |",
                  f"| steady-state error | {_fmt(s['steady_state_error_m'], 1e3, 2)} mm |", ""]
    t = metrics["tracking"]
    if t:
        lines += ["## Tracking", "", "| metric | value |", "| --- | --- |",
                  f"| RMS error | {_fmt(t['rms_error_m'], 1e3, 2)} mm |",
                  f"| max error | {_fmt(t['max_error_m'], 1e3, 2)} mm |",
                  f"| counted | {t['counted_s']:.1f} s (from {metrics['options']['track_transient']:g} s after each "
                  "phase start) |", ""]
    effort = metrics["control_effort"]
    if effort:
        lines += ["## Control effort", "", "| valve | RMS from neutral [V] | max from neutral [V] | "
                  "mean rate [V/s] | saturated |", "| --- | --- | --- | --- | --- |"]
        for axis in ("x", "y"):
            e = effort[f"valve_{axis}"]
            sat = effort.get("saturated_fraction", {}).get(axis)
            lines.append(f"| {axis} | {e['rms_from_neutral_V']:.3f} | {e['max_from_neutral_V']:.3f} | "
                         f"{e['mean_abs_rate_V_per_s']:.2f} | {_fmt(sat, 100)} % |")
        lines.append("")
    lines += ["## Rates (as received)", "", "| topic | messages | rate [Hz] | period median [ms] | "
              "period p99 [ms] | max gap [ms] |", "| --- | --- | --- | --- | --- | --- |"]
    for topic, r in metrics["rates"].items():
        lines.append(f"| {topic} | {r['count']} | {_fmt(r.get('rate_hz'))} | {_fmt(r.get('period_median_ms'), 1, 2)} "
                     f"| {_fmt(r.get('period_p99_ms'), 1, 2)} | {_fmt(r.get('max_gap_ms'), 1, 1)} |")
    lines.append("")
    lines += _end_stop_lines(metrics.get("end_stops") or {})
    faults = metrics["faults"]
    lines += ["## Faults", ""]
    if faults["modes"]:
        lines.append("Controller time in mode: " + ", ".join(
            f"{name} {100 * share:.1f} %" for name, share in faults["modes"].items()) + ".")
        lines.append("")
    if faults["controller"]:
        lines += ["| controller fault | first [s] | total [s] |", "| --- | --- | --- |"]
        lines += [f"| {name} | {f['first_s']:.2f} | {f['duration_s']:.2f} |"
                  for name, f in faults["controller"].items()]
    else:
        lines.append("No controller faults.")
    if faults["diagnostics"]:
        lines += ["", "| diagnostic | level | first [s] | count | message |", "| --- | --- | --- | --- | --- |"]
        lines += [f"| {d['name']} | {d['level']} | {d['first_s']:.2f} | {d['count']} | {d['message']} |"
                  for d in faults["diagnostics"]]
    else:
        lines += ["", "No diagnostics above OK."]
    if faults["controller_messages"]:
        lines += ["", "| controller said | first [s] | times |", "| --- | --- | --- |"]
        lines += [f"| {m['message']} | {m['first_s']:.2f} | {m['times']} |" for m in faults["controller_messages"]]
    lines.append("")
    if metrics["estimation_rms_error"]:
        lines += ["## Estimation (RMS of estimate - true)", "", "| state | RMS error |", "| --- | --- |"]
        lines += [f"| {name} | {value:.3g} |" for name, value in metrics["estimation_rms_error"].items()]
        lines.append("")
    if metrics["events"]:
        lines += ["## Events", "", "| t [s] | event |", "| --- | --- |"]
        lines += [f"| {e['t_s']:.2f} | {e['what']} |" for e in metrics["events"]]
        lines.append("")
    lines += ["## Phases", "", "| start [s] | end [s] | kind | trajectory | cause |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {p['start_s']:.2f} | {p['end_s']:.2f} | {p['kind']} | {p['trajectory']} | {p['cause']} |"
              for p in metrics["phases"]]
    lines += ["", "Figures: `figures/overview.png` (and `.pdf`), `path`, `position`, `velocity`, `valves`, "
              "`estimate` where recorded.", ""]
    return "\n".join(lines)


def _plant_lines(plant: dict | None) -> list[str]:
    """Which simulated plant ran (the simulator's "simulated plant" status), and what of it was drawn."""
    if not plant:
        return []
    lines = ["## Plant", "", f"Simulated: {plant['name']}.", ""]
    drawn = {k: v for k, v in plant["values"].items() if k != SEED_KEY}
    if drawn:
        lines += ["| drawn (differs from nominal) | value |", "| --- | --- |"]
        lines += [f"| {k} | {v} |" for k, v in drawn.items()]
        lines.append("")
    return lines


def _end_stop_lines(stops: dict) -> list[str]:
    if not stops:
        return []
    touched = {axis: e for axis, e in stops.items() if e["contacts"]}
    if not touched:
        return ["## End stops", "", "The plate never touched an end stop.", ""]
    lines = ["## End stops", "", "**The plate touched its end stops**: the results are not those of a free plate.",
             "", "| axis | contacts | time at the stop [s] | first [s] |", "| --- | --- | --- | --- |"]
    lines += [f"| theta_{axis} | {e['contacts']} | {e['time_s']:.3f} | {e['first_s']:.2f} |"
              for axis, e in touched.items()]
    return [*lines, ""]


def write_report(bag: Path, out: Path, options: analysis.Options | None = None) -> Written:
    bag = Path(bag)
    if not bag.is_dir():
        raise ReportError(f"{bag} is not a bag directory")
    if not is_complete(bag):
        recovered = recover(bag)
        print(f"report: {bag} was not closed (recorder killed?): recovered {recovered.message_count} messages")
    try:
        data, config = read_bag(bag)
        result = analysis.metrics(data, options or analysis.Options())
    except ValueError as error:  # no messages, no ball position, no reference
        raise ReportError(f"{bag}: {error}") from None
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    write_figures(data, figures, plate_size_from(config))
    md, js = out / "metrics.md", out / "metrics.json"
    md.write_text(markdown(result, bag))
    js.write_text(json.dumps(result, indent=2, allow_nan=True) + "\n")
    return Written(md, js, figures, result)


#: Comparison rows: (title, metrics -> value or None, scale, digits).
COMPARED = (
    ("settling [s]", lambda m: m["settling"].get("settling_time_s"), 1.0, 2),
    ("overshoot [mm]", lambda m: m["settling"].get("overshoot_m"), 1e3, 1),
    ("steady-state error [mm]", lambda m: m["settling"].get("steady_state_error_m"), 1e3, 2),
    ("tracking RMS [mm]", lambda m: m["tracking"].get("rms_error_m"), 1e3, 2),
    ("tracking max [mm]", lambda m: m["tracking"].get("max_error_m"), 1e3, 2),
    ("valve x max from neutral [V]", lambda m: m["control_effort"].get("valve_x", {}).get("max_from_neutral_V"), 1, 3),
    ("valve x RMS from neutral [V]", lambda m: m["control_effort"].get("valve_x", {}).get("rms_from_neutral_V"), 1, 3),
    ("peak plate angle [rad]", lambda m: m.get("peak_plate_angle_rad"), 1.0, 4),
)


def comparison_markdown(results: dict[str, dict]) -> str:
    lines = [f"# Comparison: {' vs '.join(results)}", "", "![overlay](overlay.png)", "",
             "| metric | " + " | ".join(results) + " |", "| --- |" + " ---: |" * len(results)]
    for title, get, scale, digits in COMPARED:
        lines.append(f"| {title} | " + " | ".join(_fmt(get(m), scale, digits) for m in results.values()) + " |")
    lines.append("")
    return "\n".join(lines)


def write_comparison(bags: dict[str, Path], out: Path, options: analysis.Options | None = None) -> Path:
    """``bags``: label -> bag of the same experiment; comparison.md/.json and the overlay in ``out``."""
    datas, results = {}, {}
    for label, bag in bags.items():
        try:
            datas[label], _ = read_bag(Path(bag))
            results[label] = analysis.metrics(datas[label], options or analysis.Options())
        except (ValueError, OSError) as error:
            raise ReportError(f"{bag}: {error}") from None
        true = datas[label].series.get("true")
        if true is not None and len(true):
            results[label]["peak_plate_angle_rad"] = float(max(abs(true["theta_x"]).max(), abs(true["theta_y"]).max()))
    out.mkdir(parents=True, exist_ok=True)
    write_overlay(datas, out)
    (out / "comparison.json").write_text(json.dumps(results, indent=2, allow_nan=True) + "\n")
    markdown_file = out / "comparison.md"
    markdown_file.write_text(comparison_markdown(results))
    return markdown_file


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="report", description=__doc__)
    p.add_argument("bag", type=Path, nargs="+", help="bag directory (with metadata.yaml); several with --compare")
    p.add_argument("--compare", action="store_true",
                   help="compare the bags (one experiment under several controllers; each labelled by its run)")
    p.add_argument("--out", type=Path, help="output directory (default: <bag>/../report)")
    defaults = analysis.Options()
    p.add_argument("--settle-band", type=float, default=defaults.settle_band, help="[m] settled within this error")
    p.add_argument("--steady-window", type=float, default=defaults.steady_window,
                   help="[s] steady-state error over the last part of a hold phase")
    p.add_argument("--track-transient", type=float, default=defaults.track_transient,
                   help="[s] tracking error counted from this long after a phase starts")
    args = p.parse_args(argv)
    options = analysis.Options(settle_band=args.settle_band, steady_window=args.steady_window,
                               track_transient=args.track_transient)
    if args.compare:
        bags = {bag.resolve().parent.name: bag for bag in args.bag}
        try:
            written = write_comparison(bags, args.out or args.bag[0].resolve().parent.parent / "comparison", options)
        except (ReportError, OSError, ValueError) as error:
            print(f"report: {error}", file=sys.stderr)
            return 1
        print(f"comparison: {written}")
        return 0
    if len(args.bag) > 1:
        p.error("several bags need --compare")
    try:
        written = write_report(args.bag[0], args.out or args.bag[0].resolve().parent / "report", options)
    except (ReportError, OSError, ValueError) as error:
        print(f"report: {error}", file=sys.stderr)
        return 1
    print(f"metrics: {written.markdown}\n         {written.json}\nfigures: {written.figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
