"""The soak's figures from what scripts/soak.sh wrote into OUT (standard library only).

usage: python3 scripts/soak_report.py OUT

- RSS per process of the stack: at the end of the warm-up (the first tenth of the run) and at the end, and
  the growth in MB per hour, a least-squares slope over the samples after the warm-up; the same slope of its
  anonymous memory alone (RssAnon, where a leak shows: VmRSS also counts the binary's code pages, which
  become resident as code paths first run); its CPU time per simulated second in the first and the last
  tenth after the warm-up (the work it does per unit of simulated time, whatever else loads the machine: a
  process whose cost per period grows as the run goes on shows here); each process's thread count at the
  same two points.
- .rrd bytes per recorded step: each recording's size over its episode's steps (stack eval's summary), the
  first tenth of the episodes against the last, and the slope of bytes per step against episode length
  (zero when a file grows linearly with its episode).
- Wall time per simulated control period: the run is lock-stepped, so this is throughput; the first tenth of
  the run against the last tenth (a stack that slows as it runs shows here), every tenth, and its trend (a
  least-squares slope over one-minute windows, in % per hour, with its standard error).
- Each process's share of the stack's CPU time, first against last tenth: on a shared VM whose speed moves
  (by 10 % within an hour here) every process's cost moves alike, so a share that grows is a process doing
  more per period, whatever the machine did.
- The machine's own speed (probe.csv: the CPU time of a fixed piece of work every 30 s), per tenth, as
  context only: it moves with the machine but not in proportion to the stack (29 % faster over an hour in
  which the stack's period shortened by 10 %), so nothing is divided by it.
- The dataset the collections appended to: `replay verify`'s result (our reader and pyarrow).
Writes OUT/report.json and OUT/report.md and prints the markdown.
"""
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

CONTROL_PERIOD_S = 0.01  # the daemons' and simulator's tick
POLICY_PERIOD_S = 0.1  # one recorded step


def least_squares(points):
    """The least-squares line through (x, y) points: (slope, mean x, mean y, sum of squared x deviations); the
    slope is 0 for fewer than two distinct x."""
    n = len(points)
    if n < 2:
        return 0.0, float("nan"), float("nan"), 0.0
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    if sxx == 0:
        return 0.0, mx, my, sxx
    return sum((x - mx) * (y - my) for x, y in points) / sxx, mx, my, sxx


def slope(points):
    """Least-squares slope of (x, y) points; 0 for fewer than two distinct x."""
    return least_squares(points)[0]


def in_tenth(t, k, duration_s):
    """Whether instant t of the run falls in its k-th tenth (0-based)."""
    return duration_s * k / 10 < t <= duration_s * (k + 1) / 10


def mean(values):
    return sum(values) / len(values) if values else float("nan")


def simulated_s(recs, start_s, end_s):
    """Simulated seconds of the episodes whose recordings were finished between two instants of the run."""
    return sum(r["steps"] for r in recs if start_s < r["finished_s"] <= end_s) * POLICY_PERIOD_S


def rss_table(out, duration_s, recs):
    by_process = defaultdict(list)
    threads = defaultdict(list)
    anon = defaultdict(list)
    cpu = defaultdict(list)
    with open(out / "rss.csv") as f:
        for row in csv.DictReader(f):
            key = (row["process"], row["pid"])
            by_process[key].append((float(row["t_s"]), float(row["rss_kb"]) / 1024))
            if row.get("threads"):
                threads[key].append((float(row["t_s"]), int(row["threads"])))
            if row.get("rss_anon_kb"):
                anon[key].append((float(row["t_s"]), float(row["rss_anon_kb"]) / 1024))
            if row.get("cpu_s"):
                cpu[key].append((float(row["t_s"]), float(row["cpu_s"])))
    warm = duration_s / 10
    rows = []
    for (name, pid), samples in sorted(by_process.items()):
        after = [(t, mb) for t, mb in samples if t >= warm]
        if len(after) < 2:
            continue
        rows.append({
            "process": name,
            "pid": int(pid),
            "rss_after_warmup_mb": round(after[0][1], 1),
            "rss_end_mb": round(after[-1][1], 1),
            "growth_mb_per_h": round(slope(after) * 3600, 2),
            "samples": len(after),
        })
        anon_after = [(t, mb) for t, mb in anon[(name, pid)] if t >= warm]
        if len(anon_after) >= 2:
            rows[-1]["anon_growth_mb_per_h"] = round(slope(anon_after) * 3600, 2)
        # CPU seconds per simulated second in the first and the last tenth after the warm-up.
        used = [(t, c) for t, c in cpu[(name, pid)] if t >= warm]
        if len(used) >= 4:
            span = (used[-1][0] - used[0][0]) / 10
            first = [u for u in used if u[0] <= used[0][0] + span]
            last = [u for u in used if u[0] >= used[-1][0] - span]
            for label, window in (("first", first), ("last", last)):
                simulated = simulated_s(recs, window[0][0], window[-1][0]) if len(window) >= 2 else 0
                if simulated > 0:
                    cpu_ms = (window[-1][1] - window[0][1]) * 1e3
                    rows[-1][f"cpu_ms_per_simulated_s_{label}_tenth"] = round(cpu_ms / simulated, 1)
        # Threads (sampled since the soak counted them): a leaked thread per episode shows here first.
        counted = [(t, n) for t, n in threads[(name, pid)] if t >= warm]
        if counted:
            rows[-1]["threads_after_warmup"] = counted[0][1]
            rows[-1]["threads_end"] = counted[-1][1]
    return rows


def recordings(out, summary):
    steps = {Path(r["recording"]).name: r["steps"] for r in summary["results"] if r.get("recording")}
    rows = []
    with open(out / "rrd.csv") as f:
        for row in csv.DictReader(f):
            n = steps.get(row["file"])
            if n:
                rows.append({"file": row["file"], "bytes": int(row["bytes"]), "steps": n,
                             "finished_s": float(row["finished_s"])})
    rows.sort(key=lambda r: r["file"])
    return rows


def per_tenth(recs, duration_s, wall_per_period):
    """Wall ms per control period in each tenth of the run, by when the recordings were finished."""
    tenths = []
    for k in range(10):
        rs = [r for r in recs if in_tenth(r["finished_s"], k, duration_s)]
        tenths.append(round(wall_per_period(rs) * 1e3, 3))
    return tenths


def period_trend(recs, duration_s, window_s=60.0):
    """Least-squares trend of the wall time per control period over windows of `window_s`: (% per hour, its
    standard error in % per hour), relative to the mean period; None with fewer than 3 windows."""
    points = []
    k = 0
    while (k + 1) * window_s <= duration_s:
        start, end = k * window_s, (k + 1) * window_s
        steps = sum(r["steps"] for r in recs if start < r["finished_s"] <= end)
        if steps:
            points.append(((start + end) / 2, window_s / (steps * POLICY_PERIOD_S / CONTROL_PERIOD_S)))
        k += 1
    n = len(points)
    if n < 3:
        return None
    b, mx, my, sxx = least_squares(points)
    residual = sum((y - my - b * (x - mx)) ** 2 for x, y in points)
    se = (residual / (n - 2) / sxx) ** 0.5
    return round(b * 3600 / my * 100, 2), round(se * 3600 / my * 100, 2)


def probe_tenths(out, duration_s):
    """The probe's mean CPU time (ms) in each tenth of the run; None without probe.csv."""
    path = out / "probe.csv"
    if not path.exists():
        return None
    with open(path) as f:
        samples = [(float(r["t_s"]), float(r["probe_cpu_ms"])) for r in csv.DictReader(f) if r["probe_cpu_ms"]]
    return [round(mean([ms for t, ms in samples if in_tenth(t, k, duration_s)]), 1) for k in range(10)]


def add_cpu_shares(rss):
    """Each process's share (%) of the stack's CPU per simulated second, first and last tenth."""
    for label in ("first", "last"):
        key = f"cpu_ms_per_simulated_s_{label}_tenth"
        total = sum(r[key] for r in rss if key in r)
        for r in rss:
            if key in r and total:
                r[f"cpu_share_{label}_tenth_percent"] = round(r[key] / total * 100, 2)


def main(out):
    out = Path(out)
    summary = json.loads((out / "eval.json").read_text().strip().splitlines()[-1])
    duration_s = summary["seconds"]
    recs = recordings(out, summary)
    rss = rss_table(out, duration_s, recs)
    add_cpu_shares(rss)
    tenth = max(1, len(recs) // 10)
    per_step = [r["bytes"] / r["steps"] for r in recs]
    # Throughput: wall time per simulated control period, from when each recording was finished (its mtime).
    first = [r for r in recs if r["finished_s"] <= duration_s / 10]
    last = [r for r in recs if r["finished_s"] >= duration_s * 9 / 10]

    def wall_per_period(rs):
        if len(rs) < 2:
            return float("nan")
        span = max(r["finished_s"] for r in rs) - min(r["finished_s"] for r in rs)
        periods = sum(r["steps"] for r in rs[1:]) * POLICY_PERIOD_S / CONTROL_PERIOD_S
        return span / periods if periods else float("nan")

    early, late = wall_per_period(first), wall_per_period(last)
    trend = period_trend(recs, duration_s)
    verify_text = (out / "verify.json").read_text().strip() if (out / "verify.json").exists() else ""
    verify = json.loads(verify_text.splitlines()[-1]) if verify_text else {"ok": False}
    report = {
        "hours": round(duration_s / 3600, 3),
        "episodes": summary["episodes"],
        "successes": summary["successes"],
        "rss": rss,
        "rrd": {
            "recordings": len(recs),
            "bytes_per_step_first_tenth": round(mean(per_step[:tenth]), 1),
            "bytes_per_step_last_tenth": round(mean(per_step[-tenth:]), 1),
            "bytes_per_step_slope_per_step": round(slope([(r["steps"], b) for r, b in zip(recs, per_step)]), 3),
        },
        "wall_ms_per_control_period": {
            "first_tenth": round(early * 1e3, 4),
            "last_tenth": round(late * 1e3, 4),
            "drift_percent": round((late - early) / early * 100, 2) if early == early and early else None,
            "tenths": per_tenth(recs, duration_s, wall_per_period),
            "trend_percent_per_hour": trend and trend[0],
            "trend_standard_error_percent_per_hour": trend and trend[1],
        },
        "machine_probe_cpu_ms_tenths": probe_tenths(out, duration_s),
        "dataset": verify,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    lines = [
        f"Soak of {report['hours']} h: {summary['episodes']} lock-stepped episodes "
        f"({summary['successes']} succeeded), {len(recs)} recordings measured.",
        "",
        "| process | RSS after warm-up (MB) | RSS at the end (MB) | growth (MB/h) | anonymous memory's growth (MB/h) "
        "| CPU ms per simulated s, first / last tenth | share of the stack's CPU (%), first / last tenth "
        "| threads after warm-up / at the end |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['process']} | {r['rss_after_warmup_mb']} | {r['rss_end_mb']} | {r['growth_mb_per_h']} | "
              f"{r.get('anon_growth_mb_per_h', '?')} | "
              f"{r.get('cpu_ms_per_simulated_s_first_tenth', '?')} / "
              f"{r.get('cpu_ms_per_simulated_s_last_tenth', '?')} | "
              f"{r.get('cpu_share_first_tenth_percent', '?')} / {r.get('cpu_share_last_tenth_percent', '?')} | "
              f"{r.get('threads_after_warmup', '?')} / {r.get('threads_end', '?')} |"
              for r in rss]
    rrd = report["rrd"]
    wall = report["wall_ms_per_control_period"]
    pyarrow = verify.get("pyarrow", {})
    lines += [
        "",
        f"- .rrd bytes per step: {rrd['bytes_per_step_first_tenth']} (first tenth of the episodes), "
        f"{rrd['bytes_per_step_last_tenth']} (last tenth); slope against episode length "
        f"{rrd['bytes_per_step_slope_per_step']} bytes per step per step.",
        f"- Wall time per simulated control period: {wall['first_tenth']} ms (first tenth of the run), "
        f"{wall['last_tenth']} ms (last tenth): drift {wall['drift_percent']} %; by tenths "
        f"{', '.join(str(v) for v in wall['tenths'])} ms; trend {wall['trend_percent_per_hour']} % per hour "
        f"(standard error {wall['trend_standard_error_percent_per_hour']}).",
        f"- Machine speed probe (CPU ms of a fixed piece of work), mean by tenths: "
        f"{', '.join(str(v) for v in report['machine_probe_cpu_ms_tenths'] or ['none'])}.",
        f"- Dataset: {verify.get('episodes', '?')} episodes, {verify.get('frames', '?')} frames read by our "
        f"reader; pyarrow: {'ok' if pyarrow.get('ok') else 'FAILED'}.",
    ]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    print(text, end="")
    return 0 if pyarrow.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
