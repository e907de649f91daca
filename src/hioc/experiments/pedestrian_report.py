"""The markdown report of the pedestrian experiment (paper 000, Sec. 5.3): numbers and verdicts."""

from __future__ import annotations

from typing import Any

import numpy as np

from hioc.runs.protocol import markdown_table

__all__ = ["claim_sentence", "report"]

CLAIM = "IOHC (angle-history value features) has a lower validation NLL than the Gibbs model"


def _interval(ci: dict[str, float], digits: int = 2) -> str:
    if not np.isfinite(ci["low"]):
        return f"{ci['mean']:.{digits}f}"
    return f"{ci['mean']:.{digits}f} [{ci['low']:.{digits}f}, {ci['high']:.{digits}f}]"


def claim_sentence(split: dict[str, Any] | None, label: str) -> str:
    """The verdict on the paper's claim for one split, in words computed from the ranking."""
    if split is None:
        return f"{label}: not run."
    ranking = split.get("ranking")
    if ranking is None:
        return f"{label}: too few seeds for a verdict."
    outcome = ranking["iohc_outcome"]
    p = ranking["p_value"]
    p_text = "" if p is None or not np.isfinite(p) else f" (one-sided paired p = {p:.3g})"
    if outcome == "yes":
        verdict = f"the claim holds: IOHC beats Gibbs{p_text}"
    elif outcome == "tie":
        verdict = f"not shown: IOHC and Gibbs tie by the rule{p_text}"
    elif outcome == "no":
        verdict = f"the claim FAILS: Gibbs beats IOHC{p_text}"
    else:
        verdict = "undetermined (too few seeds)"
    return f"{label}: {verdict}; rule: {ranking['rule']}."


def report(result: Any) -> str:
    """The whole report: setup, Fig. 4 numbers with intervals, verdicts, prediction table."""
    c = result.config
    w = result.world
    s = result.summary
    main, large = s["main"], s["large"]
    lines = [
        "# Pedestrian prediction in an office (paper 000, Sec. 5.3, Fig. 4)",
        "",
        f"Walkers simulated by JuPedSim (collision-free speed model) in layout `{w.layout.name}` "
        f"({w.shape[0]} x {w.shape[1]} cells of {100 * w.cell:g} cm, "
        f"{int((~w.blocked).sum())} free, 8-connected). State features: "
        + ", ".join(w.feature_names)
        + f". IOHC value features: angles to the last {c.n_lags} displacements. "
        f"Exponentiated gradient, {c.max_iter} iterations per stage (IOHC: 3 stages; Gibbs: "
        f"{3 * c.max_iter} in its one stage, the same budget).",
        "",
        "The paper (Fig. 4) shows IOHC's validation NLL well below Gibbs's for 20 training and 20 "
        "validation tracks of real pedestrians; it gives no numbers. Our walkers are simulated, "
        "so the numbers below are not the paper's.",
        "",
        "## Validation NLL (mean per trajectory; mean over seeds with 95% t-interval)",
        "",
    ]
    rows = []
    for label, split, runs, n_tr, n_va in (
        ("paper split", main, result.main, c.n_train, c.n_val),
        ("larger split", large, result.large, c.large_train, c.large_val),
    ):
        if split is None:
            continue
        steps = np.mean([r["val_steps"] for r in runs]) / max(n_va, 1)
        rows.append(
            [
                f"{label} ({n_tr} train / {n_va} validation)",
                len(runs),
                _interval(split["val_nll"]["Gibbs"]),
                _interval(split["val_nll"]["IOHC"]),
                _interval(split["difference"]),
                f"{steps:.0f}",
            ]
        )
    lines.append(
        markdown_table(
            ["split", "seeds", "Gibbs", "IOHC", "Gibbs - IOHC", "steps per validation track"],
            rows,
        )
    )
    lines += [
        "",
        "**Claim** (paper 000, Sec. 5.3): " + CLAIM + ".",
        "",
        "- " + claim_sentence(main, "Paper split"),
        "- " + claim_sentence(large, "Larger split"),
        "",
        "Per seed (validation NLL, Gibbs / IOHC): "
        + "; ".join(
            f"seed {r['seed']}: {r['val_nll']['Gibbs']:.2f} / {r['val_nll']['IOHC']:.2f}"
            for r in result.main + result.large
        ),
        "",
        f"Walkers dropped as stuck (JuPedSim deadlocks) per seed: "
        f"{[r['dropped'] for r in result.main + result.large]}.",
        "",
        "## Prediction on the held-out walkers of the paper split",
        "",
        f"{c.n_samples} sampled walks per walker and model. MHD: modified Hausdorff distance between "
        "a sampled start-to-goal walk (cell centres) and the real track, metres. Error after 2 s / "
        f"5 s: distance between the real position and a sampled continuation of the first "
        f"{c.observe:g} s, walked at the walker's observed speed (walkers whose track lasts long "
        "enough). Turning angles: total variation distance between the sampled walks' and the "
        "real projected paths' distributions over 0/45/90/135/180 degrees. Mean over seeds with "
        "95% t-interval.",
        "",
    ]
    pred = s["prediction"]
    rows = []
    for name in ("Gibbs", "IOHC", "constant velocity"):
        p = pred[name]
        rows.append(
            [
                name,
                _interval(p["mhd"]) if "mhd" in p else "-",
                _interval(p["err2"]),
                _interval(p["err5"]),
                _interval(p["angle_tv"], 3) if "angle_tv" in p else "-",
            ]
        )
    lines.append(
        markdown_table(
            ["model", "MHD (m)", "error after 2 s (m)", "error after 5 s (m)", "turning-angle TV"],
            rows,
        )
    )
    first = result.main[0]["prediction"]
    hist_rows = [["real (projected)", *[f"{v:.3f}" for v in first["real_angle_histogram"]]]]
    for name in ("Gibbs", "IOHC"):
        hist_rows.append([name, *[f"{v:.3f}" for v in first[name]["angle_histogram"]]])
    lines += [
        "",
        f"Turning-angle distribution, seed {result.main[0]['seed']}:",
        "",
        markdown_table(["paths", "0 deg", "45 deg", "90 deg", "135 deg", "180 deg"], hist_rows),
        "",
        "Figures: `fig4_validation_nll.png` (Fig. 4: validation NLL per iteration and all "
        "trajectories), `sampled_vs_real.png`, `prediction.png`.",
    ]
    return "\n".join(lines)
