"""What goes on each run's report page, built from the files the run already wrote.

- the demo: both viewers' videos side by side, who looked at whom, messages and blinks sent and
  received, latency p50/p99, a latency histogram and the contact sheet;
- `gazelink bench latency`: the per-stage table and its plot;
- the study's analysis: the per-condition table and its plots.

Each function writes `index.html` (gazelink.report) into the run's folder and returns its path.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from gazelink import report

DEMO_HISTOGRAM = "latency_histogram.png"


def _ms(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _load(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def _existing(folder: Path, names: list[str]) -> tuple[str, ...]:
    return tuple(n for n in names if (folder / n).is_file())


# ------------------------------------------------------------------ the demo

def looks(folder: Path, sites: list[str]) -> report.Table:
    """Per viewer and remote avatar: the share of the viewer's frames in which the avatar's
    lines of sight met the viewer, another participant, or nobody (the receivers' timelines)."""
    rows = []
    for viewer in sites:
        path = folder / f"timeline-{viewer}.jsonl"
        entries = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
        counts: dict[str, Counter[str]] = {}
        for entry in entries:
            for avatar, state in entry["avatars"].items():
                counts.setdefault(avatar, Counter())[state.get("looking_at", "")] += 1
        for avatar, c in sorted(counts.items()):
            total = sum(c.values())
            for target, n in sorted(c.items(), key=lambda kv: -kv[1]):
                whom = {"you": f"{viewer.upper()} (the viewer)", "": "nobody (looking elsewhere)"}.get(
                    target, target.upper())
                rows.append((viewer.upper(), avatar.upper(), whom, f"{100 * n / total:.0f} %", str(n)))
    return report.Table("Who looked at whom (share of each viewer's frames)",
                        ("at viewer", "avatar of", "looks at", "share", "frames"), tuple(rows))


def demo_messages(summary: dict[str, Any], sends: dict[str, dict[str, Any]]) -> report.Table:
    rows = []
    for site, info in summary["sites"].items():
        lat = info.get("one_way_latency_ms") or {}
        sent = info["sent_by_this_site"]
        rows.append((site.upper(), str(sent.get("gaze", 0)), str(sends[site].get("blink_events", sent.get("blink", 0))),
                     str(info["received_from_others"].get("gaze", 0)), str(info["blink_events_received"]),
                     str(info["missed_blinks"]), str(info["decode_errors"]), _ms(lat.get("p50")),
                     _ms(lat.get("p99")), str(info["frames"]), str(info["late_frames"])))
    return report.Table("Messages, blinks and one-way latency per site",
                        ("site", "gaze sent", "blinks sent", "gaze received", "blinks received from the others",
                         "blinks missed",
                         "decode errors", "latency p50 ms", "latency p99 ms", "video frames", "late frames"),
                        tuple(rows))


def latency_histogram(samples: dict[str, list[float]], path: Path) -> Path:
    """One histogram per viewing site of the one-way latency (sender capture → receiver takes
    the message), with its p50 and p99 marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.container import BarContainer

    fig, ax = plt.subplots(figsize=(8, 3.6))
    every = np.concatenate([np.asarray(v, float) for v in samples.values() if len(v)])
    hi = float(np.percentile(every, 99.5)) * 1.1 if len(every) else 1.0
    bins = np.linspace(0.0, max(hi, 0.5), 60)
    for site, values in samples.items():
        v = np.asarray(values, float)
        if not len(v):
            continue
        p50, p99 = np.percentile(v, [50, 99])
        _, _, bars = ax.hist(np.clip(v, 0, bins[-1]), bins=bins.tolist(), alpha=0.55,
                             label=f"at {site.upper()}: p50 {p50:.2f} ms, p99 {p99:.2f} ms (n={len(v)})")
        assert isinstance(bars, BarContainer)  # one data set, histtype "bar"
        color = bars.patches[0].get_facecolor()
        ax.axvline(p50, color=color, linestyle="--")
        ax.axvline(p99, color=color, linestyle=":")
    ax.set_xlabel("one-way latency, sender capture → receiver (ms); -- p50, ··· p99")
    ax.set_ylabel("messages")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def demo_page(folder: str | Path) -> Path:
    """The demo's page, from summary.json, the send/receive stats and the timelines in `folder`."""
    folder = Path(folder)
    summary = _load(folder / "summary.json")
    sites = list(summary["sites"])
    sends = {s: _load(folder / f"send-{s}.json") for s in sites}
    receives = {s: _load(folder / f"receive-{s}.json") for s in sites}
    samples = {s: r.get("one_way_latency_samples_ms") or [] for s, r in receives.items()}
    images = []
    notes = [summary.get("notes", "")]
    if any(samples.values()):
        latency_histogram(samples, folder / DEMO_HISTOGRAM)
        images.append(report.Image(DEMO_HISTOGRAM, "One-way latency"))
    else:
        notes.append("no latency samples in the receivers' stats: no histogram")
    images.append(report.Image(Path(summary["contact_sheet"]).name,
                               "Contact sheet: moments of eye contact, looking away and blinks, per viewer"))
    videos = tuple(report.Video(Path(summary["sites"][s]["video"]).name,
                                f"what the viewer at {s.upper()} sees") for s in sites)
    how = "through a proxy" if len(sites) > 2 else "peer to peer"
    logs = sorted(p.name for p in folder.glob("*.log"))
    files = _existing(folder, ["summary.json", "session.gzr"] + [f"{k}-{s}.json" for s in sites
                                                                  for k in ("send", "receive")]
                      + [f"timeline-{s}.jsonl" for s in sites] + logs)
    page = report.Page(
        title="gazelink demo",
        subtitle=f"{len(sites)} sites on loopback ({how}), {summary['duration_s']:g} s; layout "
                 f"{summary.get('layout', '')}",
        videos=videos, tables=(looks(folder, sites), demo_messages(summary, sends)), images=tuple(images),
        files=files, notes=tuple(n for n in notes if n))
    return report.write(folder, page)


# ------------------------------------------------------------------ gazelink bench latency

def bench_latency_page(folder: str | Path) -> Path:
    """The latency bench's page, from latency.json and latency.png in `folder`."""
    folder = Path(folder)
    result = _load(folder / "latency.json")
    rows = []
    for stage, st in result["stages"].items():
        rows.append((stage, _ms(st.get("p50")), _ms(st.get("p95")), _ms(st.get("p99")), _ms(st.get("max")),
                     str(st.get("n", 0))))
    m = result.get("machine", {})
    cpu = result.get("cpu_fraction", {})
    facts = report.Table("Run", ("", ""), (
        ("samples rendered / sent", f"{result['samples_rendered']} / {result['samples_sent']}"),
        ("CPU sender / receiver", f"{cpu.get('sender', 0):.0%} / {cpu.get('receiver', 0):.0%}"),
        ("bytes per gaze sample", str(result.get("wire_bytes_per_gaze_sample", ""))),
        ("renderer", str(result.get("renderer", ""))),
        ("machine", f"{m.get('cpu', '?')}, {m.get('cpus', '?')} CPUs"),
    ))
    page = report.Page(
        title="gazelink bench latency", subtitle=result["settings"],
        tables=(report.Table("Per stage (ms)", ("stage", "p50", "p95", "p99", "max", "n"), tuple(rows)), facts),
        images=tuple(report.Image(n, "Latency histogram and per-stage bars")
                     for n in _existing(folder, ["latency.png"])),
        files=_existing(folder, ["latency.json"]))
    return report.write(folder, page)


# ------------------------------------------------------------------ the study's analysis

def study_page(folder: str | Path) -> Path:
    """The study analysis's page, from summary.json, means.csv and the plots in `folder`."""
    folder = Path(folder)
    doc = _load(folder / "summary.json")
    rows = []
    for c in doc["conditions"]:
        contact = c.get("contact") or {}
        # an open end: the range runs past the offsets tested
        low = ("≤ " if contact.get("open_low") else "") + _ms(contact.get("low_cm"))
        high = ("≥ " if contact.get("open_high") else "") + _ms(contact.get("high_cm"))
        rows.append((c["condition"], f"{c['distance_m']:g}", f"{c['head_yaw_deg']:g}", str(c["participants"]),
                     str(c["trials"]), low, high,
                     _ms(c["width_cm"]), _ms(c["width_deg"]), _ms(c.get("bias_cm")), _ms(c["cone_width_cm"])))
    table = report.Table(
        f"Eye-contact range per condition (mean rating ≥ {doc['contact_level']:g})",
        ("condition", "distance m", "head yaw °", "participants", "trials", "from cm", "to cm", "width cm",
         "width °", "bias cm", f"{doc['gaze_cone_deg']:g}° cone cm"), tuple(rows))
    plots = {"rating_vs_offset_cm.png": "Mean rating against the gaze offset (cm)",
             "rating_vs_angle_deg.png": "Mean rating against the visual angle (°)",
             "width_summary.png": "Eye-contact width per condition",
             # written by `gazelink study observe` (the model observer) only
             "observer_accuracy.png": "The model observer's estimate against the true gaze point"}
    plots |= {p.name: f"Example frame: {p.stem.removeprefix('frame_')}" for p in sorted(folder.glob("frame_*.png"))}
    csvs = sorted(p.name for p in folder.glob("*.csv") if p.name != "means.csv")
    page = report.Page(
        title="gazelink study: analysis", subtitle=f"real person's width {doc['real_person_width_cm']:g} cm",
        tables=(table,),
        images=tuple(report.Image(n, caption) for n, caption in plots.items() if (folder / n).is_file()),
        files=_existing(folder, ["means.csv", "summary.json", "observer.json", *csvs]))
    return report.write(folder, page)
