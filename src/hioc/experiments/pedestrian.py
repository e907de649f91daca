"""Pedestrian prediction in an office (paper 000, Sec. 5.3, Fig. 4), walkers simulated by JuPedSim.

The paper's laser-tracker data is private. Here the walkers come from JuPedSim's collision-free
speed model (:mod:`hioc.worlds.office.walkers`) in a built-in office layout
(:mod:`hioc.worlds.office.layout`: 15 cm cells, 8-connected, state features = the obstacle map
blurred by four Gaussians + object presence + step length). Their tracks are projected onto the
grid and two models are fitted by exponentiated gradient (Algorithm 1, adaptive step):

* **Gibbs**: the Gibbs IOC model of Eq. 1, state features only;
* **IOHC**: Eq. 2 with the action value features of Sec. 5.3, the angles between the action's
  displacement and the last ``n_lags`` displacements (:class:`hioc.value_features.AngleHistory`),
  fitted by the three stages of Sec. 3.

As in the paper, both are trained on 20 trajectories and validated on 20 others; the estimators'
callbacks record the validation NLL (mean per trajectory) at every iterate (Fig. 4, left). A larger
split gives a second, sharper comparison. Both run on several seeds (each a new simulation), and
the claim "IOHC's validation NLL is below Gibbs's" is decided by :func:`hioc.verdicts.best_of`.

Prediction, not only likelihood: for every held-out walker we sample whole walks from its start to
its goal (modified Hausdorff distance to the real track, turning-angle distribution), and
continuations of its first ``observe`` seconds (final-position error after 2 s and 5 s, beside a
constant-velocity extrapolation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

import hioc
from hioc.experiments import pedestrian_predict as pp
from hioc.runs.protocol import RunResult
from hioc.value_features import AngleHistory
from hioc.verdicts import best_of
from hioc.worlds.office import office_world, project_track, simulate_walkers

__all__ = ["Config", "PedestrianResult", "run"]

MODELS = ("Gibbs", "IOHC")


@dataclass(frozen=True)
class Config:
    """Settings of the Sec. 5.3 experiment.

    Attributes
    ----------
    seed : int
        First seed; seeds ``seed .. seed + n_seeds - 1`` each simulate new walkers.
    n_seeds : int
        Seeds of the paper's 20/20 split.
    layout : str
        Built-in office layout (open_office, meeting_room, two_rooms).
    n_train, n_val : int
        The paper's split: 20 training and 20 validation trajectories.
    large_train, large_val : int
        The larger split (a second comparison).
    large_seeds : int
        Seeds of the larger split (0: skip it).
    max_iter : int
        Iterations per stage (IOHC has three stages; Gibbs gets three times as many in its one).
    n_lags : int
        Previous displacements in the angle-history features.
    n_samples : int
        Sampled walks per held-out walker.
    observe : float
        Seconds of a held-out track observed before its continuation is predicted.
    rel_margin, alpha : float
        Parameters of the best-of verdict rule.
    """

    seed: int = 0
    n_seeds: int = 5
    layout: str = "open_office"
    n_train: int = 20
    n_val: int = 20
    large_train: int = 60
    large_val: int = 60
    large_seeds: int = 3
    max_iter: int = 20
    n_lags: int = 3
    n_samples: int = 10
    observe: float = 2.0
    rel_margin: float = 0.01
    alpha: float = 0.05

    @classmethod
    def quick(cls) -> Config:
        """CI variant: 3 seeds (the fewest the verdict rule decides on), a 10/8 split, short fits,
        2 sampled walks per held-out walker, no large split (sampling walks step by step costs most;
        8 held-out walkers, was 10 until 2026-12-22, for the test suite's time)."""
        return cls(n_seeds=3, n_train=10, n_val=8, large_seeds=0, max_iter=8, n_samples=2)


def _walkers(world, n: int, seed: int) -> tuple[list, list, list, int]:
    """``n`` projected walkers of one seed: tracks, demonstrations, entry times, dropped count."""
    tracks, dropped = simulate_walkers(world, int(n * 1.25) + 4, np.random.default_rng(seed))
    keep_t, keep_d, keep_e = [], [], []
    for tr in tracks:
        demo, times = project_track(world, tr.trajectory)
        if demo.nodes.size >= 4:  # a walk of a few cells (between neighbouring seats) is no walk
            keep_t.append(tr)
            keep_d.append(demo)
            keep_e.append(times)
    if len(keep_d) < n:
        raise hioc.HiocError(
            f"seed {seed}: only {len(keep_d)} of the {len(tracks)} simulated walkers gave usable "
            f"tracks ({dropped} got stuck); {n} are needed. Try another seed or layout."
        )
    return keep_t[:n], keep_d[:n], keep_e[:n], dropped


def _fit(train, val, vf, max_iter: int) -> tuple[hioc.GibbsIOC, dict[str, list]]:
    """Fit one model, recording the validation NLL at every iterate through the callback."""
    model = hioc.GibbsIOC(value_features=vf, max_iter=max_iter, progress=False)
    vset = hioc.DecisionSet(val, vf)
    curve: dict[str, list] = {"stage": [], "train": [], "val": []}

    def record(est: hioc.GibbsIOC, rec: dict[str, Any]) -> None:
        curve["stage"].append(rec["stage"])
        curve["train"].append(float(rec["loss"]))
        curve["val"].append(float(-est.score(vset)))

    model.fit(train, callback=record)
    return model, curve


def _ci(values: Any) -> dict[str, float]:
    """Mean and 95% t-interval over seeds."""
    v = np.asarray(values, dtype=np.float64)
    m = float(v.mean())
    if v.size < 2:
        return {"mean": m, "low": float("nan"), "high": float("nan"), "n": int(v.size)}
    half = float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return {"mean": m, "low": m - half, "high": m + half, "n": int(v.size)}


def _predict(world, models, tracks, demos, entry, config: Config, rng) -> dict[str, Any]:
    """Prediction measures of both models (and constant velocity) on the held-out walkers."""
    g = world.graph
    out: dict[str, Any] = {m: {"mhd": [], "err2": [], "err5": [], "angles": []} for m in MODELS}
    out["constant velocity"] = {"err2": [], "err5": []}
    real_angles: list[np.ndarray] = []
    examples: list[dict[str, Any]] = []
    for k, (tr, demo, times) in enumerate(zip(tracks, demos, entry, strict=True)):
        real_xy = tr.trajectory.configurations
        real_angles.append(pp.turning_angles(world.centres(demo.nodes)))
        ex = {"real": real_xy, "start": demo.start, "goal": demo.goal}
        for name, model in models.items():
            walks = model.sample(
                g, demo.start, demo.goal, config.n_samples, rng, max_steps=50 * demo.nodes.size
            )
            pts = [world.centres(w) for w in walks]
            out[name]["mhd"].append(np.mean([pp.modified_hausdorff(p, real_xy) for p in pts]))
            out[name]["angles"].append(np.concatenate([pp.turning_angles(p) for p in pts]))
            ex[name] = pts
        if k < 4:
            examples.append(ex)
        t0 = config.observe
        duration = tr.trajectory.duration
        if duration < t0 + 2.0:
            continue
        seen = times <= t0
        prefix = demo.nodes[: max(int(seen.sum()), 1)]
        if prefix[-1] == demo.goal:
            continue
        x_obs = tr.trajectory.at(np.linspace(0.0, t0, 21))
        speed = float(np.sum(np.linalg.norm(np.diff(x_obs, axis=0), axis=1)) / t0)
        x0 = tr.trajectory.at([t0])[0]
        velocity = (x0 - tr.trajectory.at([t0 - 0.5])[0]) / 0.5
        horizons = [(2.0, "err2")] + ([(5.0, "err5")] if duration >= t0 + 5.0 else [])
        n_steps = int(np.ceil(speed * 5.0 / world.cell)) + 2
        for name, model in models.items():
            walks = pp.continue_walks(model, g, demo.goal, prefix, config.n_samples, n_steps, rng)
            for h, key in horizons:
                truth = tr.trajectory.at([t0 + h])[0]
                errs = []
                for w in walks:
                    path = np.vstack([x0, world.centres(w[prefix.size - 1 :])])
                    errs.append(np.linalg.norm(pp.position_along(path, speed * h) - truth))
                out[name][key].append(float(np.mean(errs)))
        for h, key in horizons:
            truth = tr.trajectory.at([t0 + h])[0]
            out["constant velocity"][key].append(float(np.linalg.norm(x0 + velocity * h - truth)))
    real_hist = pp.angle_histogram(np.concatenate(real_angles))
    summary: dict[str, Any] = {"real_angle_histogram": real_hist.tolist(), "examples": examples}
    for name in (*MODELS, "constant velocity"):
        row = {
            key: float(np.mean(v)) if len(v) else float("nan")
            for key, v in out[name].items()
            if key != "angles"
        }
        row["n_err2"], row["n_err5"] = len(out[name]["err2"]), len(out[name]["err5"])
        if name in MODELS:
            hist = pp.angle_histogram(np.concatenate(out[name]["angles"]))
            row["angle_histogram"] = hist.tolist()
            row["angle_tv"] = float(0.5 * np.abs(hist - real_hist).sum())
        summary[name] = row
    return summary


def _one_seed(world, seed: int, n_train: int, n_val: int, config: Config, predict: bool):
    tracks, demos, entry, dropped = _walkers(world, n_train + n_val, seed)
    train, val = demos[:n_train], demos[n_train:]
    vf = AngleHistory(config.n_lags)
    gibbs, g_curve = _fit(train, val, None, 3 * config.max_iter)
    iohc, i_curve = _fit(train, val, vf, config.max_iter)
    res: dict[str, Any] = {
        "seed": seed,
        "dropped": dropped,
        "curves": {"Gibbs": g_curve, "IOHC": i_curve},
        "val_nll": {"Gibbs": g_curve["val"][-1], "IOHC": i_curve["val"][-1]},
        "val_steps": int(sum(d.nodes.size - 1 for d in val)),
        "weights": {"Gibbs": gibbs.weights_.tolist(), "IOHC": iohc.weights_.tolist()},
        "tracks": [t.trajectory.configurations for t in tracks],
    }
    if predict:
        rng = np.random.default_rng(seed + 7919)
        res["prediction"] = _predict(
            world,
            {"Gibbs": gibbs, "IOHC": iohc},
            tracks[n_train:],
            val,
            entry[n_train:],
            config,
            rng,
        )
    return res


def _split_summary(runs: list[dict[str, Any]], config: Config) -> dict[str, Any]:
    scores = {m: [r["val_nll"][m] for r in runs] for m in MODELS}
    out: dict[str, Any] = {
        "seeds": [r["seed"] for r in runs],
        "val_nll": {m: _ci(v) for m, v in scores.items()},
        "difference": _ci(np.subtract(scores["Gibbs"], scores["IOHC"])),
        "per_seed": scores,
    }
    if len(runs) >= 2:
        ranking = best_of(scores, rel_margin=config.rel_margin, alpha=config.alpha)
        out["ranking"] = {
            "winner": ranking.winner,
            "tied": list(ranking.tied),
            "summary": ranking.summary(),
            "rule": ranking.rule,
            "iohc_outcome": ranking.outcome_for("IOHC"),
            "p_value": ranking.p_values.get("Gibbs" if ranking.best_mean == "IOHC" else "IOHC"),
            "best_mean": ranking.best_mean,
            "margin": ranking.margin,
        }
    return out


def run(config: Config | None = None, *, progress: bool = True) -> PedestrianResult:
    """Run the experiment (see the module docstring); ``progress`` shows a bar on a terminal."""
    from hioc._progress import progress as progress_iter

    config = Config() if config is None else config
    world = office_world(config.layout)
    jobs = [
        (s, config.n_train, config.n_val, True)
        for s in range(config.seed, config.seed + config.n_seeds)
    ]
    jobs += [
        (1000 + s, config.large_train, config.large_val, False)
        for s in range(config.seed, config.seed + config.large_seeds)
    ]
    runs = [
        _one_seed(world, s, n_tr, n_va, config, predict=pr)
        for s, n_tr, n_va, pr in progress_iter(jobs, desc="pedestrian seeds", enabled=progress)
    ]
    main, large = runs[: config.n_seeds], runs[config.n_seeds :]
    pred = {}
    for name in (*MODELS, "constant velocity"):
        keys = [k for k in main[0]["prediction"][name] if not k.startswith(("n_", "angle_h"))]
        pred[name] = {k: _ci([r["prediction"][name][k] for r in main]) for k in keys}
    return PedestrianResult(
        config=config,
        world=world,
        main=main,
        large=large,
        summary={
            "main": _split_summary(main, config),
            "large": _split_summary(large, config) if large else None,
            "prediction": pred,
        },
    )


@dataclass
class PedestrianResult(RunResult):
    """Curves, NLLs with intervals, prediction measures; writes markdown, JSON and PNG."""

    config: Config
    world: Any
    main: list[dict[str, Any]]
    large: list[dict[str, Any]]
    summary: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        def slim(r: dict[str, Any]) -> dict[str, Any]:
            keep = {k: v for k, v in r.items() if k not in ("tracks", "prediction")}
            if "prediction" in r:
                keep["prediction"] = {k: v for k, v in r["prediction"].items() if k != "examples"}
            return keep

        return {
            "config": asdict(self.config),
            "world": {
                "layout": self.world.layout.name,
                "shape": list(self.world.shape),
                "cell": self.world.cell,
                "free_cells": int((~self.world.blocked).sum()),
                "features": list(self.world.feature_names),
            },
            "summary": self.summary,
            "main": [slim(r) for r in self.main],
            "large": [slim(r) for r in self.large],
        }

    def to_markdown(self) -> str:
        from hioc.experiments.pedestrian_report import report

        return report(self)

    def figures(self, out_dir: Path) -> list[Path]:
        from hioc.experiments.pedestrian_figures import draw_all

        return draw_all(self, Path(out_dir))
