"""`safeland demo`: everything the package does, on a synthetic scene with exact ground truth.

The demo needs no data and no network: it renders a seeded aerial scene, computes the geometric cues from
its depth, maps safety with the shipped default model, chooses landing sites with the library's default
footprint (`safeland.landing.LandingSpec`: a 0.5 m aircraft with a 0.5 m margin), and runs the motion
components (ego-motion, tracking with camera-motion compensation, trajectory forecasting) on a short
simulated flight, ending with landing sites chosen on its dynamic map (the tracked agents' forecast corridors). Every figure in the report is computed here against the
simulator's ground truth.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from safeland import viz
from safeland.io import atomic_path, ensure_out_dir, refuse_existing, write_png
from safeland.landing.picture import draw_sites
from safeland.landing.spec import DEFAULT_FOOTPRINT_M as FOOTPRINT_M
from safeland.landing.spec import DEFAULT_MARGIN_M as MARGIN_M

BODY_RADIUS_M = 0.5  # of the moving agents, for their forecast corridors
N_OBSERVED, N_FUTURE = 20, 24  # frames of the simulated flight at 5 fps: seen, then used as the truth


def _ground_line(predictor, gsd: float) -> str:
    """What the model could and could not resolve at the scene's ground resolution, for the report."""
    g = predictor.ground
    if g is None:
        return "the model records no working ground resolution; it sees the scene at its training short side."
    person_px = 0.5 / g.working_m
    return (f"the scene was resampled from {gsd * 100:.1f} to the model's working {g.working_m * 100:.1f} cm/px "
            f"(trained on {g.train_m[0] * 100:.1f}-{g.train_m[1] * 100:.1f} cm/px), where a person (0.5 m) spans "
            f"{person_px:.0f} px and a car (4.5 m) {4.5 / g.working_m:.0f} px. It resolves ground down to "
            f"{g.resolves_m * 100:.1f} cm/px: "
            + ("this scene is within that band." if g.resolves(gsd) else
               "this scene is coarser, so its maps lose confidence and no site is chosen.")
            + " Objects under about two working pixels (10 cm weeds, kerbs) it cannot resolve at any altitude.")


def _static_part(out: Path, seed: int, model: str, lines: list[str]) -> None:
    from safeland import metrics
    from safeland.static import cues
    from safeland.static.predictor import LANDING_ZOOMS, Predictor
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, select_sites
    from safeland.landing.benchmark import judge_site
    from safeland.sim import render_scene
    from safeland.types import SafetyMap

    # 1280x960 from 40 m: 3.6 cm/px, inside the band the shipped model resolves (docs/ground_scale.md)
    frame = render_scene(seed=seed, size_px=(1280, 960), altitude_m=40.0, pitch_deg=0.0, hfov_deg=60.0)
    cam = frame.camera
    dfi = cues.dfi(frame.depth_m, K=cam.K, up=cam.up_in_camera())
    write_png(out / "scene.png", frame.rgb)
    write_png(out / "truth_ranks.png", viz.rank_palette(frame.ranks))
    write_png(out / "cues_dfi.png", viz.to_rgb(dfi))

    t0 = time.perf_counter()
    predictor = Predictor.load(model)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    gsd = cam.gsd_m()  # the scene's ground resolution, given to the model: it resamples to its working one
    pred = predictor.predict(frame.rgb, gsd_m=gsd)
    predict_s = time.perf_counter() - t0
    write_png(out / "pred_ranks.png", viz.rank_palette(pred.ranks))
    write_png(out / "pred_heat.png", viz.score_heat(pred.score))
    write_png(out / "pred_overlay.png", viz.overlay(frame.rgb, viz.rank_palette(pred.ranks), 0.45))

    amse = metrics.amse(pred.ranks, frame.ranks)
    # The landing decision uses the cautious multi-resolution map, as `safeland map --sites` does.
    decision_map = merge_cautious([pred] + predictor.predict_zooms(frame.rgb, zooms=LANDING_ZOOMS[1:], gsd_m=gsd))
    spec = LandingSpec(camera=cam)  # the default footprint and margin, nominal mode
    selection = select_sites(decision_map, spec)
    too_coarse = predictor.ground_refusal(gsd)
    if too_coarse:  # as `safeland map --sites` decides (landing_map_predictor)
        selection = replace(selection, sites=[], refusal=too_coarse)
    oracle = select_sites(SafetyMap.from_ranks(frame.ranks), spec)
    sites_png = draw_sites(frame.rgb, decision_map, selection)
    write_png(out / "sites.png", sites_png)
    write_png(out / "panel.png", viz.panel(
        [frame.rgb, viz.rank_palette(frame.ranks), dfi, viz.rank_palette(pred.ranks), sites_png],
        ["scene", "true ranks", "DFI cues", "predicted ranks", "landing sites"], height_px=240))

    lines += [
        "## Static scene",
        f"Seeded synthetic scene {seed}, 1280x960, nadir camera at 40 m, 60 deg field of view "
        f"(ground sampling {gsd * 100:.1f} cm/px).", "",
        f"- Ground resolution: {_ground_line(predictor, gsd)}",
        f"- Model `{model}`: loaded in {load_s:.2f} s, one map in {predict_s:.2f} s on this CPU.",
        f"- Against the simulator's exact ranks (the model never saw synthetic scenes): mIoU "
        f"{metrics.miou(pred.ranks, frame.ranks):.3f}, pixel accuracy {metrics.pixel_accuracy(pred.ranks, frame.ranks):.3f}, "
        f"very-unsafe AMSE {_fmt(amse['very_unsafe'])}, total AMSE {_fmt(amse['total'])}.",
    ]
    if selection.best is not None:
        best = selection.best
        verdict = judge_site(frame.ranks, best.center_px, best.radius_px)
        east, north = best.center_m if best.center_m else (float("nan"), float("nan"))
        lines.append(
            f"- Best site for a {FOOTPRINT_M} m aircraft + {MARGIN_M} m margin: pixel "
            f"({best.center_px[0]:.0f}, {best.center_px[1]:.0f}), {east:+.1f} m east / {north:+.1f} m north of "
            f"the nadir point, clearance {_fmt(best.clearance_m)} m, score {best.score:.2f}; on the true map it "
            f"{'TOUCHES UNSAFE GROUND' if verdict['unsafe'] else 'is safe'} (mean true rank "
            f"{_fmt(verdict['mean_gt_rank'])}). {len(selection.sites)} distinct site(s) returned.")
    else:
        lines.append(f"- No site: {selection.refusal}")
    lines.append(f"- Choosing on the true map instead gives {len(oracle.sites)} site(s)"
                 + (f"; the best at pixel ({oracle.best.center_px[0]:.0f}, {oracle.best.center_px[1]:.0f})."
                    if oracle.best else f": {oracle.refusal}."))
    lines += ["", "![panel](panel.png)", ""]


def _dynamic_part(out: Path, seed: int, lines: list[str]) -> None:
    import supervision as sv

    from safeland.dynamic.egomotion import corner_error_px, map_points
    from safeland.dynamic.forecast.predictors import ConstantVelocity, ade_fde
    from safeland.sim import simulate_sequence
    from safeland.dynamic.video import VideoSafety

    # 20 observed frames; the simulator's next 24 (4.8 s) are the future the landing is judged against
    scen = simulate_sequence(seed=seed, n_frames=N_OBSERVED + N_FUTURE, fps=5.0, size_px=(512, 384), altitude_m=30.0)
    shape = scen.frames[0].rgb.shape[:2]
    # the chain of `safeland video`, with the simulator's agent boxes as the detections: ego-motion, tracking
    # with CMC and forecasting (the landing below is chosen on the frame's exact static ranks)
    vs = VideoSafety(gsd_m=scen.frames[0].camera.gsd_m(), fps=scen.fps, detector=None, predictor=None,
                     map_px=max(shape), radius_m={"person": BODY_RADIUS_M}, choose_site=False)
    errors, est_pairs, switches, last_id, ego_s = [], [], 0, {}, 0.0
    result = None
    for t, frame in enumerate(scen.frames[:N_OBSERVED]):
        boxes, agent_ids = [], []
        for a in scen.agents:
            b = a.boxes_xyxy[t]
            if np.isfinite(b).all() and a.visible_px[t] >= 20:
                boxes.append(b)
                agent_ids.append(a.agent_id)
        boxes_arr = np.asarray(boxes, dtype=np.float32).reshape(-1, 4)
        dets = sv.Detections(xyxy=boxes_arr, confidence=np.ones(len(boxes_arr), np.float32)) if len(boxes_arr) \
            else sv.Detections.empty()
        result = vs.update(frame.rgb, detections=dets)
        ego_s += result.timings_ms["egomotion"] / 1000.0
        H = result.motion.H_prev_to_cur
        if t > 0:
            errors.append(corner_error_px(H, scen.homographies_to_next[t - 1], shape))
            est_pairs.append(H)
        tracks = result.tracks
        for tid, det in zip(tracks.ids, tracks.det_index):
            agent = agent_ids[int(det)]
            if agent in last_id and last_id[agent] != int(tid):
                switches += 1
            last_id[agent] = int(tid)

    # Forecast each agent's ground-contact point in the image of frame `now`, 8 steps ahead. Its past image
    # positions were seen by a moving camera: mapped into the current frame with the estimated ego-motion
    # they extrapolate well; taken raw, the camera's own motion corrupts the forecast (thesis Ch. 5).
    obs, pred = 8, 8
    now = obs - 1
    first_from = scen.homographies_to_first  # exact: frame t -> frame 0
    true_to_now = [np.linalg.inv(first_from[now]) @ first_from[t] for t in range(obs + pred)]
    est_to_now = [np.eye(3)] * obs
    for t in range(now - 1, -1, -1):
        est_to_now[t] = est_to_now[t + 1] @ est_pairs[t]
    raw = np.stack([a.foot_px[:obs] for a in scen.agents])
    comp = np.stack([[map_points(est_to_now[t], a.foot_px[t][None])[0] for t in range(obs)] for a in scen.agents])
    future = np.stack([[map_points(true_to_now[t], a.foot_px[t][None])[0] for t in range(obs, obs + pred)]
                       for a in scen.agents])
    cv = ConstantVelocity(pred_len=pred)
    ade_raw, fde_raw = ade_fde(cv.predict(raw).mean, future)
    ade_comp, fde_comp = ade_fde(cv.predict(comp).mean, future)
    frames_png = [scen.frames[i].rgb for i in (0, N_OBSERVED // 2, N_OBSERVED - 1)]
    write_png(out / "flight.png", viz.panel(frames_png, ["frame 0", "middle", "last"], height_px=200))
    lines += [
        "## Moving camera and moving agents",
        f"A {N_OBSERVED}-frame flight at {scen.fps:g} fps (512x384, 30 m, drifting, yawing and descending) with "
        f"{len(scen.agents)} walking and driving agents; exact homographies and tracks from the simulator.", "",
        f"- Ego-motion (default method, movers masked): median corner error {np.median(errors):.2f} px, "
        f"max {np.max(errors):.2f} px, {1000 * ego_s / N_OBSERVED:.0f} ms per frame.",
        f"- Tracking (ByteTrack with camera-motion compensation, simulator boxes as detections): "
        f"{len(last_id)} agents tracked, {switches} identity switch(es).",
        f"- Forecasting in the current image (constant velocity, {obs} observed -> {pred} predicted steps): "
        f"past positions mapped through the estimated ego-motion give ADE {float(np.mean(ade_comp)):.1f} px / "
        f"FDE {float(np.mean(fde_comp)):.1f} px; taken raw, with the camera's motion left in, "
        f"ADE {float(np.mean(ade_raw)):.1f} px / FDE {float(np.mean(fde_raw)):.1f} px.",
        "", "![flight](flight.png)", "",
    ]
    _dynamic_landing(out, scen, vs, result, lines)


def _dynamic_landing(out: Path, scen, vs, result, lines: list[str]) -> None:
    """Sites at the flight's last observed frame on its exact static ranks, without and with the tracked agents'
    forecast corridors, each judged on where the simulator's agents really go during the next 4.8 s."""
    from safeland.dynamic.egomotion import map_points
    from safeland.landing import LandingSpec, select_sites
    from safeland.types import SafetyMap

    now = N_OBSERVED - 1
    frame = scen.frames[now]
    static = SafetyMap.from_ranks(frame.ranks, confidence=np.ones(frame.ranks.shape, np.float32))
    fc = result.forecasts  # the forecasts of `result`'s frame, `now`, kept in the reference frame between samples
    dyn_map = vs.dynamic_map(static, fc)
    centres = fc.positions_px
    spec = LandingSpec(camera=frame.camera)
    choices = {"static map": select_sites(static, spec), "dynamic map": select_sites(dyn_map, spec)}
    # the truth: every agent's ground point over the next N_FUTURE frames, in the pixels of frame `now`
    to_first = scen.homographies_to_first
    future = np.array([[map_points(np.linalg.inv(to_first[now]) @ to_first[t], a.foot_px[t][None])[0]
                        for t in range(now + 1, now + 1 + N_FUTURE)] for a in scen.agents])
    gsd = frame.camera.gsd_m()
    reach_m = spec.footprint_m / 2 + BODY_RADIUS_M  # the aircraft itself meets the agent's body
    pictures, verdicts = [], []
    for name, sel in choices.items():
        pictures.append(draw_sites(frame.rgb, dyn_map if name == "dynamic map" else static, sel))
        if sel.best is None:
            verdicts.append(f"- On the {name}: no site ({sel.refusal}).")
            continue
        nearest_m = float(np.linalg.norm(future - np.asarray(sel.best.center_px), axis=-1).min()) * gsd
        verdicts.append(f"- On the {name}: best site at pixel ({sel.best.center_px[0]:.0f}, {sel.best.center_px[1]:.0f}); "
                        f"the nearest agent comes within {nearest_m:.1f} m of it in the next {N_FUTURE / scen.fps:.1f} s, "
                        f"so the landing {'IS INTRUDED' if nearest_m < reach_m else 'stays clear'} "
                        f"(intruded below {reach_m:.2f} m).")
    pictures[1] = viz.draw_forecasts(pictures[1], centres, fc.mean_px)
    write_png(out / "dynamic.png", viz.panel(pictures, ["sites on the static map", "sites on the dynamic map"],
                                             height_px=300))
    lines += [
        "## Landing among moving agents",
        f"At the flight's last observed frame the {len(fc.ids)} tracked agents' forecasts (shipped seq2seq forecaster "
        "with its scene memory, fed the tracks through the estimated ego-motion) are drawn as corridors into the "
        f"frame's exact static ranks (`safeland.dynamic.corridors`), and sites for the {FOOTPRINT_M} m aircraft are chosen "
        "on both maps; each is judged against where the simulator's agents really go next.", "",
        *verdicts, "", "![dynamic](dynamic.png)", "",
    ]


def _fmt(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{float(v):.3f}"


DEMO_FILES = ("scene.png", "truth_ranks.png", "cues_dfi.png", "pred_ranks.png", "pred_heat.png", "pred_overlay.png",
              "sites.png", "panel.png", "flight.png", "dynamic.png", "report.md")


def run_demo(out_dir: str | Path, seed: int = 7, model: str = "default", overwrite: bool = False) -> Path:
    """Write the demo pictures and `report.md` (`DEMO_FILES`) into `out_dir`; return the report path.

    Raises:
        SafelandError: `out_dir` already holds demo files and `overwrite` is False.
    """
    if not overwrite:
        refuse_existing([Path(out_dir) / name for name in DEMO_FILES], out_dir)
    out = ensure_out_dir(out_dir)
    lines = ["# safeland demo", "",
             "Everything below was computed just now on a synthetic scene; no data or network was used.", ""]
    _static_part(out, seed, model, lines)
    _dynamic_part(out, seed, lines)
    report = out / "report.md"
    with atomic_path(report) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return report
