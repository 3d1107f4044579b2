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
  the run against the last tenth (a stack that slows as it runs shows here); and the same drift corrected
  for the machine's own speed over the run (probe.csv: the CPU time of a fixed piece of work every 30 s),
  which on a shared VM moves every process alike.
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


def slope(points):
    """Least-squares slope of (x, y) points; 0 for fewer than two distinct x."""
    n = len(points)
    if n < 2:
        return 0.0
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    if sxx == 0:
        return 0.0
    return sum((x - mx) * (y - my) for x, y in points) / sxx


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


def machine_probe(out, duration_s):
    """The probe's mean CPU time (ms) in the first and the last tenth of the run; None without probe.csv."""
    path = out / "probe.csv"
    if not path.exists():
        return None
    with open(path) as f:
        samples = [(float(r["t_s"]), float(r["probe_cpu_ms"])) for r in csv.DictReader(f) if r["probe_cpu_ms"]]
    first = [ms for t, ms in samples if t <= duration_s / 10]
    last = [ms for t, ms in samples if t >= duration_s * 9 / 10]
    if not first or not last:
        return None
    return {"first_tenth": round(mean(first), 3), "last_tenth": round(mean(last), 3)}


def corrected_drift(probe, early, late):
    """The period drift (%) with the machine's own slowing (the probe's) taken out; None without a probe."""
    if not probe or not (early == early and early):
        return None
    return round((late / early / (probe["last_tenth"] / probe["first_tenth"]) - 1) * 100, 2)


def probe_line(probe, corrected):
    if corrected is None:
        return "- Machine speed: no probe samples in the first and the last tenth (probe.csv)."
    return (f"- Machine speed probe (CPU time of a fixed piece of work): {probe['first_tenth']} ms (first tenth), "
            f"{probe['last_tenth']} ms (last tenth); period drift corrected for it: {corrected} %.")


def main(out):
    out = Path(out)
    summary = json.loads((out / "eval.json").read_text().strip().splitlines()[-1])
    duration_s = summary["seconds"]
    recs = recordings(out, summary)
    rss = rss_table(out, duration_s, recs)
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
    probe = machine_probe(out, duration_s)
    corrected = corrected_drift(probe, early, late)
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
            "drift_corrected_for_machine_speed_percent": corrected,
        },
        "machine_probe_cpu_ms": probe,
        "dataset": verify,
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    lines = [
        f"Soak of {report['hours']} h: {summary['episodes']} lock-stepped episodes "
        f"({summary['successes']} succeeded), {len(recs)} recordings measured.",
        "",
        "| process | RSS after warm-up (MB) | RSS at the end (MB) | growth (MB/h) | anonymous memory's growth (MB/h) "
        "| CPU ms per simulated s, first / last tenth | threads after warm-up / at the end |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['process']} | {r['rss_after_warmup_mb']} | {r['rss_end_mb']} | {r['growth_mb_per_h']} | "
              f"{r.get('anon_growth_mb_per_h', '?')} | "
              f"{r.get('cpu_ms_per_simulated_s_first_tenth', '?')} / "
              f"{r.get('cpu_ms_per_simulated_s_last_tenth', '?')} | "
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
        f"{wall['last_tenth']} ms (last tenth): drift {wall['drift_percent']} %.",
        probe_line(probe, corrected),
        f"- Dataset: {verify.get('episodes', '?')} episodes, {verify.get('frames', '?')} frames read by our "
        f"reader; pyarrow: {'ok' if pyarrow.get('ok') else 'FAILED'}.",
    ]
    text = "\n".join(lines) + "\n"
    (out / "report.md").write_text(text)
    print(text, end="")
    return 0 if pyarrow.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
