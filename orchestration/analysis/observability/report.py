"""The observability page: ``observability.md``, its figures and its CSVs, every number
from the study's record (:func:`.study.run_study`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from turbineshell.core import StateLayout

from .figures import authority_figure, elimination_figure, hankel_figure, sensor_loss_figure
from .study import EXHAUSTIVE_MAX, HSV_TOLERANCE, zone_label, zones_1

FOLDER = "observability"
MD_NAME = "observability.md"


def _write_csv(path: Path, header, rows) -> None:
    """A CSV with a header row."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def write(study: dict, out: Path, command: str) -> list[Path]:
    """Write the page, its figures and CSVs under ``out``; return the paths."""
    folder = out / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    auth, n = study["authority"], study["plant"].n_zones
    paths = []
    p = folder / "zone_authority.png"
    authority_figure(auth, p)
    paths.append(p)
    p = folder / "sensor_elimination.png"
    elimination_figure(study, p)
    paths.append(p)
    p = folder / "hankel_singular_values.png"
    hankel_figure(study["hsv_m"], p)
    paths.append(p)
    p = folder / "single_sensor_loss.png"
    sensor_loss_figure(study, p)
    paths.append(p)

    p = folder / "zones.csv"
    rank = {int(z): i + 1 for i, z in enumerate(study["ranking"])}
    _write_csv(p, ["zone", "half", "station", "rank", "dc_mm", "dc_mm_per_kW", "step_1h_mm",
                   "step_10h_mm", "h2_mm_sqrt_s", "cov_worst_K_if_lost", "mis_worst_K_if_lost",
                   "replayed_duty"],
               [[z + 1, "upper" if z < n // 2 else "lower", z % (n // 2) + 1, rank[z],
                 f"{auth['dc_m'][z] * 1e3:.5g}", f"{auth['dc_m_per_W'][z] * 1e6:.5g}",
                 f"{auth['step_1h_m'][z] * 1e3:.5g}", f"{auth['step_10h_m'][z] * 1e3:.5g}",
                 f"{auth['h2_m_rs'][z] * 1e3:.5g}", f"{study['cov'].first_drop[z]:.5g}",
                 f"{study['mis'].first_drop[z]:.5g}" if "mis" in study else "",
                 f"{study['zone_duty'][z]:.4f}" if "mis" in study else ""]
                for z in range(n)])
    paths.append(p)
    p = folder / "sensors.csv"
    rows = []
    for key in ("cov", "mis"):
        if key not in study:
            continue
        e = study[key]
        for i, s in enumerate(e.path):
            obs = study["obs_path"][i] if key == "cov" else {}
            rows.append([key, len(s), " ".join(str(z + 1) for z in s), f"{e.worst[i]:.5g}",
                         f"{e.midspan[i] * 1e3:.5g}", obs.get("rank", ""),
                         f"{obs['gram_min']:.4g}" if obs else "",
                         f"{obs['weakest_mode_gain']:.4g}" if obs else ""])
    _write_csv(p, ["criterion", "n_sensors", "zones", "worst_zone_K", "midspan_mm",
                   "obs_rank", "gramian_min_eig_s", "weakest_mode_gain"], rows)
    paths.append(p)
    p = folder / "hankel.csv"
    _write_csv(p, ["index", "hsv_mm", "relative"],
               [[i + 1, f"{h * 1e3:.6g}", f"{h / study['hsv_m'][0]:.4g}"]
                for i, h in enumerate(study["hsv_m"])])
    paths.append(p)
    p = folder / "layouts.csv"
    _write_csv(p, ["layout", "relays_per_half", "up_kept", "down_kept", "rank",
                   "fit_residual", "duty"],
               [[r["layout"], r["relays"], f"{r['up_kept']:.4f}", f"{r['down_kept']:.4f}",
                 r["rank"], f"{r['fit_residual']:.3g}", f"{r['duty']:.4g}"]
                for r in study["layouts"]])
    paths.append(p)
    p = out / MD_NAME
    p.write_text(page(study, command))
    paths.append(p)
    return paths


def page(study: dict, command: str) -> str:
    """The Markdown page of the study (every number from ``study``)."""
    a, n = study["authority"], study["plant"].n_zones
    half = n // 2
    cov, hsv = study["cov"], study["hsv_m"]
    mm = 1e3
    L = []
    add = L.append
    add("# Controllability and observability\n")
    add("The linear plant's Gramians, the heating zones' authority over the mid-span "
        "deflection, and the thermocouples the observer can do without. Regenerate with:\n")
    add(f"```bash\n{command}\n```\n")
    add(f"(wall time {study['wall_s']:.0f} s on the machine that wrote this page; "
        f"Gramians by {study['gram_method']}). Figures and CSVs: "
        f"[`docs/{FOLDER}/`]({FOLDER}/).\n")
    add("**Model and assumptions.** The nominal `d11` plant, linear "
        f"(`continuous_system`), its {study['plant'].n_states} temperature states (24 shell "
        "nodes, 20 blankets, the rotor; the two energy accumulators are integrators and are "
        "dropped). Inputs: the 20 heaters, 0/1 each, 34 kW rated (the ambient input is a "
        "constant and takes no part). Outputs: the mid-span deflection (the deflection "
        "model's mid-span row on upper minus lower shell nodes, positive upward) and the 20 "
        "zone thermocouples. The observer is the controller's "
        "(`turbineshell.core.observer.kalman_gain`): process noise "
        f"q = {study['q_K']} K per {study['T']:.0f} s sample on every temperature, "
        f"thermocouple noise r = {study['r_K']} K. Component variability enters the "
        "covariance criterion only through q; the second criterion below puts it into "
        "the plant itself.\n")
    tau = study["tau_h"]
    add(f"The spectrum of A is real (largest imaginary part {study['eig_max_imag']:.1e} 1/s) "
        f"and stable: time constants from {tau[-1] * 3600:.0f} s (blankets) to "
        f"{tau[0]:.0f} h (slowest, the whole shell and rotor towards ambient; the next are "
        f"{tau[1]:.1f} h and {tau[2]:.1f} h). Since Phi is Schur-stable, every "
        "thermocouple subset, even the empty one, is detectable, and the DARE always has "
        "its stabilising solution.\n")

    # --- 1. Gramians
    add("## 1. Gramians and Hankel singular values\n")
    add(f"Lyapunov residuals of the Gramians, relative: controllability "
        f"{study['res_c']:.1e}, observability {study['res_o']:.1e}. The controllability "
        "Gramian from the 20 heaters has eigenvalues from "
        f"{study['Wc_eig'][0]:.3g} down to {study['Wc_eig'][-1]:.3g} K² s: "
        "every state is reachable, but the spread says how unevenly. The observability "
        f"Gramian of the 20 thermocouples spans {study['Wo_eig'][0]:.3g} to "
        f"{study['Wo_eig'][-1]:.3g} s "
        f"(condition {study['Wo_eig'][0] / study['Wo_eig'][-1]:.2g}).\n")
    lay = StateLayout(half)
    diag = study["Wo_diag"]
    add("Output energy of a unit initial error in one state (diagonal of W_o) [s]: "
        f"a zone element {np.median(diag[study['plant'].zone_nodes]):.3g} (median), "
        f"the end half-cells {diag[[0, lay.nodes_per_half - 1]].mean():.3g} (upper) and "
        f"{diag[[lay.nodes_per_half, 2 * lay.nodes_per_half - 1]].mean():.3g} (lower), a "
        f"blanket {np.median(diag[lay.blankets]):.3g}, the rotor {diag[lay.rotor]:.3g}. "
        "A blanket is seen only through its element, and an initial blanket error dies "
        f"out within its {tau[-1] * 3600:.0f} s time constant, so it leaves little output "
        "energy; the slow rotor's error stays in every element for days. The weakest "
        f"direction of W_o is {100 * study['Wo_weakest_blanket_share']:.2f} % blanket "
        "states (a fast error that decays by itself); the rotor carries "
        f"{100 * study['Wo_strongest_rotor_share']:.0f} % of the strongest.\n")
    add("Hankel singular values of the system 20 heaters → mid-span deflection [mm] "
        "(square-root method on the two Gramians):\n")
    add("| index | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 |\n|---|" + "---|" * 8)
    add("| HSV [mm] | " + " | ".join(f"{h * mm:.3g}" for h in hsv[:8]) + " |")
    add("| relative | " + " | ".join(f"{h / hsv[0]:.2g}" for h in hsv[:8]) + " |\n")
    if study.get("hsv_control_m") is not None and study["hsv_control_complex"]:
        add(f"`control.hsvd` agrees on the leading eight to {study['hsv_control_diff']:.1g} "
            f"(relative); from index {study['hsv_control_complex']} on (values below "
            f"{study['hsv_m'][study['hsv_control_complex'] - 1] / hsv[0]:.0e} of the largest) "
            "it returns complex values, rounding, which is why the page uses the "
            "square-root method.\n")
    tb = study["tail_bound"]
    add(f"**Model order that matters:** {study['hsv_order']} values are above "
        f"{HSV_TOLERANCE:g} of the largest. The balanced-truncation bound on the error of an "
        f"order-r model, 2 Σ_(i>r) σ_i, is {tb[1] * mm:.3g} mm for r = 1, {tb[2] * mm:.3g} "
        f"for r = 2, {tb[4] * mm:.3g} for r = 4 and {tb[6] * mm:.3g} for r = 6, against "
        f"steady gains of {np.abs(a['dc_m']).min() * mm:.2f}-{np.abs(a['dc_m']).max() * mm:.2f} "
        "mm per heater.")
    if study.get("balred"):
        br = study["balred"]
        add(" `control.balred` (truncation): the largest steady-gain error over the 20 "
            "heaters, relative to the largest gain, is " + ", ".join(
                f"{100 * v:.2g} % at order {r}" for r, v in br.items()) + ".")
    add(f" One state carries most of the heaters-to-mid-span map (σ2/σ1 = "
        f"{hsv[1] / hsv[0]:.3f}); a balanced model of order 4 keeps every heater's steady "
        "gain within the percentages above, so a controller or estimator for the mid-span "
        "deflection alone needs a handful of states, not 45.\n")

    # --- 2. zones
    add("## 2. Authority of each zone over the mid-span deflection\n")
    add("![steady and 10 h mid-span gain of each heater](observability/zone_authority.png)\n")
    add("Per heater held on at 34 kW, from rest (positive = upward): steady gain "
        "-c A⁻¹ b_z, after 1 h and 10 h, and the H2 norm sqrt(c W_c,z cᵀ) "
        "(`zones.csv`). Rank by |steady gain|:\n")
    add("| rank | zone | steady [mm] | [mm/kW] | 1 h [mm] | 10 h [mm] | H2 [mm s^½] |")
    add("|---|---|---|---|---|---|---|")
    for i, z in enumerate(study["ranking"]):
        add(f"| {i + 1} | {zone_label(z, half)} | {a['dc_m'][z] * mm:+.2f} | "
            f"{a['dc_m_per_W'][z] * 1e6:+.3f} | {a['step_1h_m'][z] * mm:+.3f} | "
            f"{a['step_10h_m'][z] * mm:+.2f} | {a['h2_m_rs'][z] * mm:.3g} |")
    up, lo = a["dc_m"][:half], a["dc_m"][half:]
    h2_order = np.argsort(-a["h2_m_rs"])
    same = bool(np.array_equal(h2_order, study["ranking"]))
    ratio = up.sum() / abs(study["peak_profile_m"][-1])
    add("")
    add(f"- The sign is the convention's: an upper heater bows the shell upward "
        f"(+{up.min() * mm:.2f} to +{up.max() * mm:.2f} mm), a lower one downward "
        f"({lo.max() * mm:.2f} to {lo.min() * mm:.2f} mm). The lower zones have "
        f"{100 * np.abs(lo).sum() / up.sum():.0f} % of the upper zones' total steady "
        "authority: the lower blankets lose 1.4-2.3x more heat through their insulation "
        "(the preset's `lower_loss_profile`), so less of each heater's power reaches the "
        "shell.")
    add(f"- Authority follows the beam's sensitivity: the two mid-span stations 5 and 6 "
        f"give {up[4] * mm:.2f} mm (upper), the end stations 1 and 10 "
        f"{up[0] * mm:.2f} and {up[9] * mm:.2f} mm, "
        f"{up[[4, 5]].mean() / up[[0, 9]].mean():.2f}x less per kW. The ranking by the "
        f"H2 norm is {'the same' if same else 'close'} (Spearman rank correlation with the "
        f"steady gain {study['h2_spearman']:.2f}).")
    add(f"- All upper heaters on give {up.sum() * mm:.1f} mm steady, all lower "
        f"{lo.sum() * mm:.1f} mm. The uncontrolled cooldown's largest mid-span deflection "
        f"is {study['peak_profile_m'][-1] * mm:+.3f} mm (at {study['peak_time_h']:.0f} h), "
        f"{ratio:.0f}x less than the upper heaters' steady authority"
        + (f" (the replayed nominal cooldown of section 3 runs the heaters at a mean duty of "
           f"{100 * study['duty']:.1f} %)" if "duty" in study else "") + ".\n")
    lays = study["layouts"]
    full_rank = lays[0]["rank"]
    add("**Fewer or more zones.** Steady state, linear (`layouts.csv`). *Kept*: the "
        "fraction of the upward (upper heaters) and downward (lower heaters) mid-span "
        "authority left. *Rank*: of the steady map from the relays' differential actuation "
        "(+1 upper, -1 lower over a group of stations) to the deflections at the 10 stations "
        "and mid-span. *Residual* and *duty*: the least-squares cancellation of the "
        "uncontrolled cooldown's station profile at its largest mid-span deflection, the "
        "part left and the largest differential duty it needs (steady, unconstrained).\n")
    add("| layout | relays per half | up kept | down kept | rank | residual | duty |")
    add("|---|---|---|---|---|---|---|")
    for r in lays:
        res = "0" if r["fit_residual"] < 1e-9 else f"{100 * r['fit_residual']:.2g} %"
        add(f"| {r['layout']} | {r['relays']} | {100 * r['up_kept']:.1f} % | "
            f"{100 * r['down_kept']:.1f} % | {r['rank']} | {res} | {r['duty']:.3f} |")
    drops = [r for r in lays if r["layout"].startswith("drop station ")]
    best_drop = max(drops, key=lambda r: r["up_kept"] + r["down_kept"])
    worst_drop = min(drops, key=lambda r: r["up_kept"] + r["down_kept"])
    ends = next(r for r in lays if r["layout"].startswith("drop stations 1 and"))
    coarse = [r for r in lays if "relays per half" in r["layout"]]
    first_short = next((r for r in coarse if r["rank"] < full_rank), None)
    add("")
    add(f"- **The deflection profile has {full_rank} degrees of freedom.** The deflection "
        f"model is a beam of {full_rank} elements (the paper's), so the 11 station "
        f"deflections lie in a {full_rank}-dimensional space and any {full_rank} "
        "independent relay groups per half can cancel any steady profile: the ten "
        "stations are twice what the deflection model can tell apart. "
        + (f"Below that the profile is lost: {first_short['layout']} leaves "
           f"{100 * first_short['fit_residual']:.2g} % of the hog profile."
           if first_short else ""))
    add(f"- **Dropping a station** costs least at the ends ({best_drop['layout']}: "
        f"{100 * best_drop['up_kept']:.1f} % / {100 * best_drop['down_kept']:.1f} % of the "
        f"upward / downward mid-span authority kept), most at mid-span "
        f"({worst_drop['layout']}: {100 * worst_drop['up_kept']:.1f} % / "
        f"{100 * worst_drop['down_kept']:.1f} %). Both end stations dropped keep "
        f"{100 * ends['up_kept']:.1f} % / {100 * ends['down_kept']:.1f} %, with the profile "
        f"still cancelled (rank {ends['rank']}).")
    add("- **Merging adjacent stations** onto one relay per half keeps all the steady "
        "mid-span authority (same power) and, down to "
        f"{full_rank} relays per half, all the profile authority too; what it loses is the "
        "resolution of the *temperature* profile (each merged relay heats two elements "
        "alike), the fault tolerance of more, smaller heaters (a failed or stuck heater "
        "is then twice as large), and the per-zone thermocouple redundancy of section 4.")
    add("- **More zones** cannot add profile authority under this deflection model (it "
        f"already has {lays[0]['relays']} relays per half for {full_rank} degrees of "
        "freedom); at the same power per metre they would only split the same heat finer. "
        "What raises mid-span authority is power near mid-span: a kW at stations 5-6 "
        f"is worth {up[[4, 5]].mean() / up[[0, 9]].mean():.1f}x one at the end stations "
        f"(upper half; lower {lo[[4, 5]].mean() / lo[[0, 9]].mean():.1f}x). Smaller zones "
        "would bound the harm of a single heater fault, which this steady analysis does "
        "not measure. No plant with a different number of elements was modelled here.\n")

    # --- 3. sensors
    add("## 3. Minimal viable thermocouple set\n")
    add("![worst zone error along the elimination](observability/sensor_elimination.png)\n")
    add(f"**Bound.** Worst zone-temperature error ≤ {study['bound_K']} K (`--bound-K`). "
        "Reason: the robust controller's relay band is 1 K (`ROBUST_DESIGN.hysteresis_K`), "
        "so a zone estimate off by more than 2 K moves the relay by more than two bands, and "
        "a 2 K error at a mid-span station moves the deflection estimate by several per cent "
        "of the uncontrolled peak (docs/sensors.md).\n")
    add(f"**Criterion A, covariance (the definition).** Worst steady error = "
        "sqrt(max over the 20 zones of diag(C P_S Cᵀ)), P_S the DARE prior covariance of "
        f"the observer with the thermocouples S. One DARE of 45 states takes "
        f"{study['dare_ms']:.0f} ms; the elimination down to no sensor took "
        f"{study['cov_time_s']:.1f} s ({cov.evaluations} sets).\n")
    add("| sensors kept | zones | worst zone σ [K] | mid-span σ [mm] | obs. rank | "
        "λ_min(W_o) [s] | weakest mode gain |")
    add("|---|---|---|---|---|---|---|")
    for i, s in enumerate(cov.path):
        if len(s) in (20, 19, 18, 16, 12, 10, 8, 6, 4, 3, 2, 1, 0):
            o = study["obs_path"][i]
            add(f"| {len(s)} | {zones_1(s)} | {cov.worst[i]:.3f} | {cov.midspan[i] * mm:.4f} | "
                f"{o['rank']} | {o['gram_min']:.2g} | {o['weakest_mode_gain']:.2g} |")
    add("")
    add("*obs. rank*: numerical rank of the discrete observability matrix (SVD, relative "
        "tolerance 450 eps; a tolerance-dependent number for a plant whose modes span four "
        "decades). *λ_min(W_o)*: smallest eigenvalue of the continuous observability "
        "Gramian (0: below rounding). *Weakest mode gain*: min over the unit eigenvectors "
        "v of A of |C_S v| (PBH test; 0 = a mode the set cannot see). Every set is "
        "detectable (Φ is stable), so a weakly seen mode costs accuracy, never stability "
        "of the estimate.\n")
    ms = cov.minimal
    if ms is not None and len(ms) == 0:
        add(f"**Result A: under the observer's own noise model the bound is never "
            f"reached.** With q = {study['q_K']} K and r = {study['r_K']} K, the full set's "
            f"worst σ is {cov.worst[0]:.3f} K (mid-span {cov.midspan[0] * mm:.4f} mm) and "
            "even the open-loop predictor (no thermocouple at all, P = Φ P Φᵀ + q² I) stays "
            f"at {cov.worst[-1]:.3f} K (mid-span {cov.midspan[-1] * mm:.4f} mm), below "
            f"{study['bound_K']} K: the greedy minimal set is empty. q = {study['q_K']} K "
            "per sample says the nominal model alone predicts every zone within a fraction "
            "of a kelvin; criterion B shows that under the campaign's variability it does "
            "not. Criterion A's minimal set as a function of q (r and the bound fixed):\n")
    elif ms is not None:
        ck = study["cov_checks"]
        add(f"**Result A:** the minimal set ({ck['method']}) has {len(ck['minimal'])} "
            f"thermocouples, zones {zones_1(ck['minimal'])}, worst σ "
            f"{ck['minimal_worst']:.3f} K (full set {cov.worst[0]:.3f} K). By q (r and the "
            "bound fixed):\n")
    else:
        add(f"**Result A:** even the full set exceeds the bound ({cov.worst[0]:.3f} K). "
            "By q (r and the bound fixed):\n")
    add("| q [K/sample] | all 20 [K] | best single loss [K] | none [K] | greedy set (size) | "
        "minimal set (size) | its σ [K] | one fewer, best [K] | best swap [K] |")
    add("|---|---|---|---|---|---|---|---|---|")
    for r in study["q_sweep"]:
        g, m, c = r["greedy"], r["minimal"], r["checks"]
        if m is None:
            add(f"| {r['q_K']:g} | {r['full']:.3f} | {r['first_drop_min']:.3f} | "
                f"{r['none']:.3f} | none: the full set exceeds the bound | | | | |")
            continue
        fewer = "-"
        tried = c["exhaustive"]
        if tried and tried[-1][1] > study["bound_K"]:
            fewer = f"{tried[-1][1]:.3f} (all {tried[-1][3]} sets of {tried[-1][0]})"
        elif c["method"] == "greedy" and "one_more_min" in c:
            fewer = f"{c['one_more_min']:.3f} (its single removals)"
        elif len(m):
            fewer = f"not searched ({math.comb(20, len(m) - 1)} sets)"
        better = c.get("swap_set") and c["swap_worst"] < r["minimal_worst"]
        swap = "-" if not c.get("swap_set") else (
            f"{c['swap_worst']:.3f}" + (f" {zones_1(c['swap_set'])}" if better else ""))
        add(f"| {r['q_K']:g} | {r['full']:.3f} | {r['first_drop_min']:.3f} | {r['none']:.3f} | "
            f"{zones_1(g)} ({len(g)}) | {zones_1(m)} ({len(m)}, {c['method']}) | "
            f"{r['minimal_worst']:.3f} | {fewer} | {swap} |")
    add("")
    add("*Greedy set*: where the backward elimination stopped (dropping any one more of its "
        "thermocouples breaks the bound). *Minimal set*: the greedy set, or a smaller one "
        "found by exhaustive search of the next sizes down where affordable (at most "
        f"{EXHAUSTIVE_MAX} sets of a size). *One fewer, best*: the best worst σ of any set "
        "one smaller than the minimal set (exhaustive where it was affordable, else over the "
        "minimal set's single removals); above the bound, so no smaller set meets it. "
        "*Best swap*: the best set of the minimal set's size one swap away (a kept "
        "thermocouple for a dropped one), with its zones where it beats the minimal set's "
        "σ (the minimal set is then not the most accurate of its size, only the smallest "
        "size). P(αq, αr) = α² P(q, r): the ratio q/r decides which thermocouples matter, "
        "the scale sets the σ.\n")
    if "mis" in study:
        mis, mc = study["mis"], study["mis_checks"]
        add(f"**Criterion B, variability.** The same observer (same q, r, gain), with exact "
            f"thermocouples, on {study['draws']} plants drawn with the campaign's variability "
            "(contact resistance ±50 %, blanket losses, rotor and inter-half heat transfer "
            "±25 %): the heater sequence of the nominal robust-controller cooldown (mean duty "
            f"{100 * study['duty']:.1f} %) is replayed on each for 300 h from the hot "
            "shutdown, and the error is the largest |true − estimated| zone temperature over "
            f"time, zones and draws ({study['mis_time_s']:.0f} s for the elimination).\n")
        add("| sensors kept | zones | worst zone error [K] | worst mid-span error [mm] |")
        add("|---|---|---|---|")
        for i, s in enumerate(mis.path):
            if len(s) in (20, 19, 18, 17, 16, 15, 14, 12, 10, 6, 2, 0):
                add(f"| {len(s)} | {zones_1(s)} | {mis.worst[i]:.2f} | {mis.midspan[i] * mm:.4f} |")
        add("")
        mm_set = mis.minimal
        if mm_set is None:
            add(f"**Result B:** even the full set exceeds {study['bound_K']} K "
                f"({mis.worst[0]:.2f} K).\n")
        elif len(mm_set) == n:
            add(f"**Result B: no thermocouple can be dropped.** The full set's worst error is "
                f"{mis.worst[0]:.2f} K (mid-span {mis.midspan[0] * mm:.4f} mm), and every single "
                f"loss takes it above {study['bound_K']} K (the least costly, zone "
                f"{int(np.argmin(mis.first_drop)) + 1}, to {mis.first_drop.min():.2f} K): the "
                f"minimal viable set at {study['bound_K']} K is all 20.\n")
        else:
            add(f"**Result B:** the greedy minimal set within {study['bound_K']} K has "
                f"{len(mm_set)} thermocouples, zones {zones_1(mm_set)}, worst error "
                f"{mis.worst[mis.minimal_index]:.2f} K (full set {mis.worst[0]:.2f} K); "
                f"dropped: {zones_1(sorted(set(range(n)) - set(mm_set)))}.")
            if mc.get("swap_set"):
                add(f" Best one-for-one swap: {mc['swap_worst']:.2f} K ({mc['swap_count']} "
                    "swaps).")
            if "one_more_min" in mc:
                add(f" Dropping any one more gives at least {mc['one_more_min']:.2f} K.")
            add(" (No exhaustive search: each set is a 300 h simulation.)\n")
        duty = study["zone_duty"]
        rho = float(spearmanr(duty, mis.first_drop)[0])
        add("An unmeasured zone's error under variability is the model's error in that zone. "
            "The error when a zone's thermocouple is lost and that zone's heater duty in the "
            f"replayed cooldown have a Spearman rank correlation of {rho:.2f} (`zones.csv`: "
            "`mis_worst_K_if_lost`, `replayed_duty`; duties "
            f"{100 * duty.min():.1f}-{100 * duty.max():.1f} %). The result belongs to this "
            "cooldown's heating and these draws: a fault that shifts the heating (a failed "
            "neighbour, the x6 losses) changes which zones the model predicts worst.\n")
        add(f"**The two criteria disagree by an order of magnitude** (full set "
            f"{cov.worst[0]:.3f} K σ against {mis.worst[0]:.2f} K worst; no sensor "
            f"{cov.worst[-1]:.2f} K against {mis.worst[-1]:.1f} K): the observer's q = "
            f"{study['q_K']} K per sample stands for the variability well enough for its "
            "gain, not for the accuracy of unmeasured zones. Criterion B is the one to size "
            "a sensor set on; criterion A's numbers are a lower bound.\n")

    # --- 4. single loss
    add("## 4. Cost of losing one thermocouple\n")
    add("![worst error with each thermocouple lost](observability/single_sensor_loss.png)\n")
    fd = cov.first_drop
    add(f"Criterion A: the full set's {cov.worst[0]:.3f} K becomes "
        f"{fd.min():.3f}-{fd.max():.3f} K with one thermocouple lost; the costliest is zone "
        f"{int(np.argmax(fd)) + 1} ({fd.max():.3f} K), the cheapest zone "
        f"{int(np.argmin(fd)) + 1}.")
    if "mis" in study:
        fm = study["mis"].first_drop
        order = np.argsort(-fm)
        add(f" Criterion B: {study['mis'].worst[0]:.2f} K becomes {fm.min():.2f}-{fm.max():.2f} K; "
            "costliest " + ", ".join(f"zone {z + 1} ({fm[z]:.2f} K)" for z in order[:3])
            + ", cheapest " + ", ".join(f"zone {z + 1} ({fm[z]:.2f} K)" for z in order[::-1][:3])
            + ".")
    add(" A lost thermocouple's zone is then estimated from the model and its neighbours "
        "(`zones.csv`, columns `*_if_lost`): this is the analytical redundancy the "
        "thermocouple check uses when it replaces a flagged reading by the estimate.\n")
    add("## Limits\n")
    add("- Nominal linear model throughout; criterion A represents variability only "
        "through q (white, equal on every state), criterion B through "
        f"{study['draws']} draws of one replayed heater sequence, with exact thermocouples "
        "(no noise, no offsets) and the nominal observer gain.")
    add("- The observer here is the temperature-only design (`kalman_gain` on the 45 "
        "temperatures). The robust controller's observer adds one disturbance state per "
        "zone (`observer_disturbance_K` = 0.001 K per sample), learned while a zone's "
        "thermocouple is healthy; what that buys when a thermocouple is lost is measured on "
        "the closed loop in docs/sensors.md (worst open thermocouple 43.5 % without, 24.9 % "
        "with).")
    add("- The zone ranking and the layouts are steady-state (and 1 h / 10 h) gains of the "
        "linear plant; the relays' binary action, the blanket temperature limit and the "
        "controller's gain matrix are not part of them.")
    return "\n".join(L) + "\n"
