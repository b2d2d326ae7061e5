"""What `safeland video` writes, as data: one JSON record per frame (schema `safeland/schemas/video-frames-v1.json`),
MOTChallenge rows, and the short report with its plot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safeland.dynamic.video.pipeline import STAGES, FrameResult
from safeland.io import SCHEMAS_DIR

SCHEMA_NAME = "safeland.video.frame"
SCHEMA_VERSION = 1
SCHEMA_FILE = SCHEMAS_DIR / "video-frames-v1.json"


def _r(v, nd: int = 2):
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        return round(float(a), nd) if np.isfinite(a) else None
    return np.round(a, nd).tolist()


def frame_record(res: FrameResult, source: str = "") -> dict:
    """The JSON-ready record of one frame; all pixels are frame pixels."""
    d = res.detections
    names = d.data.get("class_name") if len(d) else None
    dets = [{"box_xyxy": _r(d.xyxy[k]), "confidence": _r(d.confidence[k], 3) if d.confidence is not None else None,
             "class": str(names[k]) if names is not None else None} for k in range(len(d))]
    tr = res.tracks
    fc = res.forecasts
    cls = {int(i): n for i, n in zip(fc.ids, fc.class_names)}
    tracks = [{"id": int(i), "box_xyxy": _r(b), "class": cls.get(int(i))} for i, b in zip(tr.ids, tr.boxes_xyxy)]
    forecasts = [{"id": int(i), "position_px": _r(p), "mean_px": _r(m, 1), "sigma_px": _r(s, 2)}
                 for i, p, m, s in zip(fc.ids, fc.positions_px, fc.mean_px, fc.sigma_px)]
    site = None
    if res.site is not None:
        s = res.site
        site = {"center_px": _r(res.to_frame_px(s.center_px)), "radius_px": _r(s.radius_px / res.map_scale),
                "center_m": _r(s.center_m), "radius_m": _r(s.radius_m), "min_rank": int(s.min_rank),
                "footprint_score": _r(res.site_score, 4), "selection_score": _r(s.score, 4)}
    m = res.motion
    return {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "source": source, "frame": res.index, "t_s": _r(res.t, 4),
            "motion": {"reliable": bool(m.reliable), "reference_index": int(m.reference_index),
                       "H_prev_to_cur": _r(m.H_prev_to_cur, 6)},
            "detections": dets, "tracks": tracks, "forecasts": forecasts,
            "static_refreshed": bool(res.static_refreshed), "detected": bool(res.detected),
            "site": site, "refusal": res.refusal, "switched": bool(res.switched), "site_event": res.site_event,
            "timings_ms": {k: _r(res.timings_ms.get(k, 0.0), 2) for k in STAGES}}


def mot_rows(res: FrameResult) -> list[tuple]:
    """(frame 1-based, id, left, top, width, height, conf) for each track of the frame."""
    tr = res.tracks
    return [(res.index + 1, int(i), float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1]), float(c))
            for i, b, c in zip(tr.ids, tr.boxes_xyxy, tr.scores)]


def summary(records: list[dict], fps: float, wall_s: float) -> dict:
    """Figures of a run from its frame records."""
    n = len(records)
    with_site = sum(r["site"] is not None for r in records)
    switches = sum(bool(r["switched"]) for r in records[1:])  # the first site is not a switch
    minutes = n / fps / 60.0 if fps else float("nan")
    stages = {k: float(np.mean([r["timings_ms"][k] for r in records])) if n else 0.0 for k in STAGES}
    return {"frames": n, "video_s": n / fps if fps else None, "with_site": with_site,
            "availability": with_site / n if n else 0.0, "site_switches": switches,
            "switches_per_min": switches / minutes if minutes else None,
            "fps_end_to_end": n / wall_s if wall_s > 0 else None, "stage_ms": stages,
            "max_agents": max((len(r["tracks"]) for r in records), default=0),
            "detected": sum(bool(r.get("detected", True)) for r in records)}


def write_report(out_dir: Path, records: list[dict], fps: float, wall_s: float, source: str,
                 interrupted: bool = False) -> Path:
    """report.md and report.png (the site's footprint score and the number of tracked agents over time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from safeland.io import atomic_path

    s = summary(records, fps, wall_s)
    t = [r["t_s"] for r in records]
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
    ax.plot(t, [np.nan if r["site"] is None else r["site"]["footprint_score"] for r in records], color="tab:green",
            label="site footprint score")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("score (0..1)")
    ax.set_ylim(0, 1.05)
    ax2 = ax.twinx()
    ax2.step(t, [len(r["tracks"]) for r in records], where="post", color="tab:red", label="tracked agents")
    ax2.set_ylabel("agents")
    ax2.set_ylim(0, max(1, s["max_agents"]) * 1.1)
    ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("site footprint score (grey: no site) and tracked agents", fontsize=9)
    for r in records:
        if r["site"] is None:
            ax.axvspan(r["t_s"], r["t_s"] + 1.0 / fps, color="0.85", lw=0)
    fig.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with atomic_path(Path(out_dir) / "report.png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    refusals = [r["refusal"] for r in records if r["refusal"]]
    lines = [f"# safeland video: {source}", "",
             f"- {s['frames']} frames ({s['video_s'] or 0:.1f} s of video at {fps:g} fps)"
             + (" - interrupted before the end" if interrupted else ""),
             f"- a site at {s['with_site']} frames ({100 * s['availability']:.1f} %); {s['site_switches']} site "
             f"switch(es)" + (f", {s['switches_per_min']:.1f} per minute" if s["switches_per_min"] is not None else ""),
             f"- at most {s['max_agents']} tracked agents in a frame; the detector ran on {s['detected']} of the frames",
             f"- {s['fps_end_to_end'] or 0:.2f} frames per second end to end (wall clock, with reading and writing)",
             "- mean ms per frame by stage: " + ", ".join(f"{k} {v:.1f}" for k, v in s["stage_ms"].items())]
    if refusals:
        lines.append(f"- last refusal: {refusals[-1]}")
    lines += ["", "![site score and agents over time](report.png)", ""]
    path = Path(out_dir) / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return path
