"""Paper 000, Sec. 5.1 and Fig. 2: Gibbs IOC on a 2-D navigation problem vs the convex surrogates.

The world (:func:`hioc.worlds.nav2d.nav2d_world`): a grid with an obstacle in the middle, 10
demonstrations from one start to one goal along several routes, cost features = 14 random radial
basis functions plus a constant, no regularisation. From the same start ``w_c = 1`` we minimise, by
exponentiated gradient,

* the NLL of Eq. 3 directly ("direct");
* the perceptron objective h (Eq. 6);
* the expert-augmentation ("replacement") objective (Sec. 4.2);
* the soft-backup objective l~ (Algorithm 2, Theorem 4.1),

under two step rules: Algorithm 1 as we read it (the paper's step is an unspecified per-iteration
``alpha_k``; we take one fixed ``alpha`` for every k, the figures) and hioc's adaptive exponentiated
gradient (backtracking, growing step). The optimiser's callback records, at every iterate, the true
NLL (the right panel of Fig. 2) and, every ``record_every`` iterates, the value of every surrogate
(how they bound the NLL). The whole experiment runs on ``n_seeds`` seeds (the world and its
demonstrations are redrawn for each), and every verdict printed comes from a stated rule in
:mod:`hioc.verdicts` applied across the seeds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import hioc
from hioc.estimators.surrogates import expert_augmentation_loss, perceptron_loss, soft_backup_loss
from hioc.optim import exponentiated_gradient
from hioc.runs.protocol import RunResult, markdown_table
from hioc.verdicts import (
    Verdict,
    best_of,
    count_outcome,
    describe_curve,
    end_trend,
    levels_off,
    rises_from_minimum,
)
from hioc.worlds.nav2d import Nav2DWorld, nav2d_world

__all__ = ["Config", "Nav2DResult", "build_world", "run"]

METHODS = ("direct", "perceptron", "replacement", "soft_backup")
SURROGATES = ("perceptron", "replacement", "soft_backup")
PROTOCOLS = ("algorithm1", "adaptive")
OBJECTIVES = {
    "direct": hioc.gibbs_nll,
    "perceptron": perceptron_loss,
    "replacement": expert_augmentation_loss,
    "soft_backup": soft_backup_loss,
}
LABELS = {
    "direct": "direct NLL (Eq. 3)",
    "perceptron": "perceptron h (Eq. 6)",
    "replacement": "replacement / expert augmentation (Sec. 4.2)",
    "soft_backup": "soft backup l~ (Algorithm 2)",
}
SHORT = {
    "direct": "direct NLL",
    "perceptron": "perceptron",
    "replacement": "replacement",
    "soft_backup": "soft backup",
}


def protocol_title(proto: str, config: Config) -> str:
    """The step rule of a protocol, in words."""
    if proto == "algorithm1":
        return (
            f"Algorithm 1 as we read it: a fixed step alpha_k = {config.fixed_step:g} for every k "
            "(the paper does not give alpha_k)"
        )
    return (
        f"hioc's adaptive exponentiated gradient: first step {config.step:g}, halved while the "
        "objective rises, grown by 1.2 after each accepted step"
    )


def stop_reason(message: str) -> str:
    """The optimiser's stop message in words (tol = 0, so "below tol" means "no decrease")."""
    if message.startswith("relative decrease below tol"):
        return "its objective stopped decreasing"
    if "step underflow" in message:
        return "no step, however small, lowered its objective"
    return message


@dataclass(frozen=True)
class Config:
    """Settings of the Sec. 5.1 experiment (defaults reproduce the paper's setup on 5 seeds).

    Attributes
    ----------
    seed : int
        The first seed; seeds ``seed .. seed + n_seeds - 1`` are run, the figures show the first.
    n_seeds : int
        Number of seeds (each draws its own world); the best-of rule needs at least 3.
    size : int
        Side of the square grid in cells.
    n_rbf : int
        Number of random radial basis cost features (the paper: 14), plus a constant.
    rbf_width : float
        RBF width as a fraction of the grid side.
    n_examples : int
        Number of demonstrations (the paper: 10).
    max_iter : int
        Iterations of exponentiated gradient on every objective.
    fixed_step : float
        The step alpha_k of Algorithm 1 as we read it (the same for every k).
    step : float
        First step of hioc's adaptive exponentiated gradient.
    record_every : int
        The surrogates are evaluated every this many iterates (the NLL at every one).
    rel_margin : float
        Margin of the best-of rule, as a fraction of the best method's mean.
    alpha : float
        Level of the best-of rule's one-sided paired t-test.
    tol : float
        Curve rules: a change within this fraction of the curve's range counts as level.
    window : float
        Curve rules: the fraction of the curve whose end slope decides "levels off".
    """

    seed: int = 0
    n_seeds: int = 5
    size: int = 32
    n_rbf: int = 14
    rbf_width: float = 0.12
    n_examples: int = 10
    max_iter: int = 1000
    fixed_step: float = 2e-4
    step: float = 0.05
    record_every: int = 5
    rel_margin: float = 0.01
    alpha: float = 0.05
    tol: float = 0.02
    window: float = 0.2

    @classmethod
    def quick(cls) -> Config:
        """A small, fast variant for CI (3 seeds, the fewest the best-of rule decides on)."""
        return cls(size=16, max_iter=20, n_seeds=3, record_every=2)

    @property
    def seeds(self) -> list[int]:
        return list(range(self.seed, self.seed + self.n_seeds))


def build_world(config: Config, seed: int | None = None) -> Nav2DWorld:
    """The world of one seed (``config.seed`` by default)."""
    seed = config.seed if seed is None else seed
    return nav2d_world(
        config.size,
        config.n_rbf,
        config.rbf_width,
        config.n_examples,
        rng=np.random.default_rng(seed),
    )


class _Track:
    """Optimiser callback: the NLL of every iterate and every surrogate every ``every`` iterates."""

    def __init__(self, data: hioc.DecisionSet, method: str, every: int) -> None:
        self.data, self.method, self.every = data, method, every
        self.objective: list[float] = []
        self.nll: list[float] = []
        self.bounds: dict[str, list[float]] = {"iteration": [], **{m: [] for m in METHODS}}
        self.best_w: np.ndarray | None = None
        self.last_w: np.ndarray | None = None

    def _bounds_at(self, i: int, w: np.ndarray, nll: float) -> None:
        self.bounds["iteration"].append(i)
        self.bounds["direct"].append(nll)
        for m in SURROGATES:
            self.bounds[m].append(OBJECTIVES[m](self.data, w)[0])

    def __call__(self, w: np.ndarray, record: dict[str, Any]) -> None:
        i = len(self.nll)
        loss = float(record["loss"])
        nll = loss if self.method == "direct" else hioc.gibbs_nll(self.data, w)[0]
        if not self.nll or nll < min(self.nll):
            self.best_w = w
        self.objective.append(loss)
        self.nll.append(nll)
        self.last_w = w
        if i % self.every == 0:
            self._bounds_at(i, w, nll)

    def finish(self) -> None:
        last = len(self.nll) - 1
        if self.bounds["iteration"][-1] != last:
            self._bounds_at(last, self.last_w, self.nll[-1])


def _optimise(data: hioc.DecisionSet, method: str, proto: str, config: Config) -> dict[str, Any]:
    """Minimise one objective from w = 1 under one step rule, tracked by the callback."""
    track = _Track(data, method, config.record_every)
    fixed = proto == "algorithm1"
    res = exponentiated_gradient(
        lambda w: OBJECTIVES[method](data, w),
        np.ones(data.n_weights),
        step=config.fixed_step if fixed else config.step,
        max_iter=config.max_iter,
        tol=0.0,
        line_search=not fixed,
        callback=track,
    )
    track.finish()
    nll = np.asarray(track.nll)
    return {
        "objective": track.objective,
        "nll": track.nll,
        "bounds": track.bounds,
        "weights": track.last_w,
        "best_weights": track.best_w,
        "argmin": int(np.argmin(nll)),
        "iterations": len(nll) - 1,
        "message": res.message,
    }


def _summarise_seed(
    data: hioc.DecisionSet, runs: dict[str, dict[str, Any]], config: Config
) -> dict[str, Any]:
    """Per-method curve statistics of one seed and one protocol, and the bound order."""
    rules = {"tol": config.tol, "window": config.window}
    out: dict[str, Any] = {"methods": {}}
    alphas = np.geomspace(1e-2, 1e3, 61)
    for m, r in runs.items():
        nll = np.asarray(r["nll"])
        # Shape vs scale: scaling w_c keeps every shortest path, so the NLL of the best
        # rescaling alpha * w separates the cost map's shape from its size.
        rescaled = [hioc.gibbs_nll(data, a * r["weights"])[0] for a in alphas]
        out["methods"][m] = {
            "nll_start": float(nll[0]),
            "nll_min": float(nll.min()),
            "argmin": int(nll.argmin()),
            "nll_final": float(nll[-1]),
            "iterations": int(nll.size - 1),
            "end": end_trend(nll, window=config.window, tol=config.tol).kind,
            "levels_off": levels_off(nll, **rules).outcome,
            "rises": rises_from_minimum(nll, tol=config.tol).outcome,
            "description": describe_curve(nll, **rules),
            "weight_norm": float(np.linalg.norm(r["weights"])),
            "nll_after_rescale": float(min(rescaled)),
        }
    w_star = runs["direct"]["weights"]
    gaps = {"nll": hioc.gibbs_nll(data, w_star)[0]}
    gaps |= {m: OBJECTIVES[m](data, w_star)[0] for m in SURROGATES}
    out["values_at_direct_final"] = gaps
    out["gaps_at_direct_final"] = {
        "perceptron": gaps["nll"] - gaps["perceptron"],
        "soft_backup": gaps["nll"] - gaps["soft_backup"],
        "replacement": gaps["replacement"] - gaps["nll"],
    }
    order, paper_order = True, True
    for r in runs.values():
        b = {k: np.asarray(v) for k, v in r["bounds"].items()}
        order &= bool(
            np.all(b["perceptron"] <= b["soft_backup"] + 1e-9)
            and np.all(b["soft_backup"] <= b["direct"] + 1e-9)
            and np.all(b["direct"] <= b["replacement"] + 1e-9)
        )
        paper_order &= bool(np.all(b["direct"] <= b["soft_backup"] + 1e-9))
    out["order_h_le_softbackup_le_nll_le_replacement"] = order
    out["paper_order_nll_le_softbackup"] = paper_order
    return out


def _verdicts(per_seed: list[dict[str, Any]], config: Config) -> list[Verdict]:
    """The paper's claims (Sec. 4.3, 5.1) and ours, each decided by a rule over the seeds."""
    q = [s["methods"] for s in per_seed]
    seeds = config.seeds
    rank = {"rel_margin": config.rel_margin, "alpha": config.alpha}

    def per_seed_values(key: str, methods: tuple[str, ...]) -> dict[str, list[float]]:
        return {m: [s[m][key] for s in q] for m in methods}

    def show(values: dict[str, list[float]]) -> str:
        return "; ".join(
            f"{SHORT[m]} " + " / ".join(f"{v:.4g}" for v in vs) for m, vs in values.items()
        )

    def ranked(claim: str, values: dict[str, list[float]], what: str) -> Verdict:
        r = best_of({SHORT[m]: v for m, v in values.items()}, **rank)
        evidence = f"{what} on seeds {', '.join(map(str, seeds))}: {show(values)} -> {r.summary()}"
        return Verdict(claim, r.outcome_for(SHORT["soft_backup"]), r.rule, evidence)

    def per_seed_claim(claim: str, flags: list[bool], rule: str, evidence: str) -> Verdict:
        return Verdict(claim, count_outcome(flags), rule, evidence)

    def seed_texts(method: str, key: str = "description") -> str:
        return "; ".join(f"seed {s}: {x[method][key]}" for s, x in zip(seeds, q, strict=True))

    curve_rule = levels_off([0.0] * 10, tol=config.tol, window=config.window).rule
    gaps = {m: [s["gaps_at_direct_final"][m] for s in per_seed] for m in SURROGATES}
    direct_final = [x["direct"]["nll_final"] for x in q]
    sb = [x["soft_backup"] for x in q]
    return [
        ranked(
            "the soft-backup approximation performs best of the approximations (Sec. 5.1)",
            per_seed_values("nll_min", SURROGATES),
            "lowest NLL reached",
        ),
        ranked(
            "(ours) soft backup learns the best cost-map shape",
            per_seed_values("nll_after_rescale", SURROGATES),
            "NLL of the best rescaling alpha * w of the final weights",
        ),
        ranked(
            "soft backup is the tightest approximation (Sec. 4.3)",
            gaps,
            "distance between surrogate and NLL at the direct run's final weights",
        ),
        per_seed_claim(
            "soft backup converges to a suboptimal solution (Sec. 5.1): its NLL levels off above "
            "the direct NLL",
            [
                x["levels_off"] == "yes" and x["nll_final"] > d
                for x, d in zip(sb, direct_final, strict=True)
            ],
            f"per seed: levels off ({curve_rule}) and its final NLL > the direct run's",
            seed_texts("soft_backup"),
        ),
        per_seed_claim(
            "soft backup's NLL levels off and does not rise significantly from its minimum "
            "(Sec. 5.1)",
            [x["levels_off"] == "yes" for x in sb],
            f"per seed: {curve_rule}",
            seed_texts("soft_backup"),
        ),
        per_seed_claim(
            "the perceptron and replacement NLLs rise from their minimum (Sec. 5.1)",
            [x["perceptron"]["rises"] == "yes" and x["replacement"]["rises"] == "yes" for x in q],
            f"per seed, both: final - min > {100 * config.tol:g}% of the curve's range",
            "perceptron: "
            + seed_texts("perceptron")
            + ". Replacement: "
            + seed_texts("replacement"),
        ),
        per_seed_claim(
            "(ours) the direct NLL has levelled off by the last iteration",
            [x["direct"]["levels_off"] == "yes" for x in q],
            f"per seed: {curve_rule}",
            seed_texts("direct"),
        ),
        per_seed_claim(
            "Eq. 9: h <= l <= l~ <= h + T log n_actions (we find h <= l~ <= l <= replacement)",
            [s["paper_order_nll_le_softbackup"] for s in per_seed],
            "per seed: l <= l~ at every recorded iterate of every run",
            "h <= l~ <= l <= replacement at every recorded iterate: "
            + ", ".join(
                f"seed {s}: {p['order_h_le_softbackup_le_nll_le_replacement']}"
                for s, p in zip(seeds, per_seed, strict=True)
            ),
        ),
    ]


@dataclass
class Nav2DResult(RunResult):
    """Curves, weights and the verdicts of Sec. 5.1 over several seeds.

    ``worlds[k]`` and ``runs[k][protocol][method]`` belong to seed ``config.seeds[k]``;
    ``summary["protocols"][protocol]`` holds the per-seed statistics and the verdicts.
    """

    config: Config
    worlds: list[Nav2DWorld]
    runs: list[dict[str, dict[str, dict[str, Any]]]]
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def world(self) -> Nav2DWorld:
        """The world of the first seed (the one the figures show)."""
        return self.worlds[0]

    def to_dict(self) -> dict[str, Any]:
        keep = ("nll", "objective", "bounds", "weights", "best_weights", "argmin", "message")
        return {
            "experiment": "nav2d",
            "paper": "000 (Ratliff et al. 2009, IOHC), Sec. 5.1, Fig. 2",
            "config": asdict(self.config),
            "seeds": [
                {
                    "seed": seed,
                    "world": {
                        "size": self.config.size,
                        "n_nodes": w.graph.n_nodes,
                        "n_edges": w.graph.n_edges,
                        "start": w.start,
                        "goal": w.goal,
                        "rbf_centres": w.centres,
                        "examples": [p.tolist() for p in w.examples],
                        "n_decisions": w.n_decisions,
                    },
                    "runs": {
                        p: {m: {k: r[k] for k in keep} for m, r in runs[p].items()}
                        for p in PROTOCOLS
                    },
                }
                for seed, w, runs in zip(self.config.seeds, self.worlds, self.runs, strict=True)
            ],
            "summary": self.summary,
        }

    def _protocol_markdown(self, proto: str) -> list[str]:
        s = self.summary["protocols"][proto]
        per_seed = [x["methods"] for x in s["per_seed"]]

        def col(m: str, key: str, fmt: str = "{:.4g}") -> str:
            return " / ".join(fmt.format(x[m][key]) for x in per_seed)

        rows = [
            [
                LABELS[m],
                col(m, "nll_start"),
                col(m, "nll_min"),
                col(m, "argmin", "{}"),
                col(m, "nll_final"),
                col(m, "iterations", "{}"),
                col(m, "end", "{}"),
                col(m, "nll_after_rescale"),
            ]
            for m in METHODS
        ]
        table = markdown_table(
            [
                "objective minimised",
                "NLL at start",
                "lowest NLL",
                "at iteration",
                "final NLL",
                "iterations run",
                "end of the curve",
                "NLL of best alpha * w_final",
            ],
            rows,
        )
        gap_rows = [
            [name, " / ".join(f"{x['values_at_direct_final'][k]:.4g}" for x in s["per_seed"])]
            for name, k in (
                ("NLL l", "nll"),
                ("perceptron h", "perceptron"),
                ("soft backup l~", "soft_backup"),
                ("replacement", "replacement"),
            )
        ]
        rules: list[str] = []
        for v in s["verdicts"]:
            if v["rule"] not in rules:
                rules.append(v["rule"])
        verdicts = markdown_table(
            ["claim", "holds?", "rule", "numbers (seeds in order)"],
            [
                [v["claim"], v["outcome"], f"R{rules.index(v['rule']) + 1}", v["evidence"]]
                for v in s["verdicts"]
            ],
        )
        verdicts += "\n\nRules: " + "; ".join(f"**R{i + 1}** {r}" for i, r in enumerate(rules))
        seeds = ", ".join(map(str, self.config.seeds))
        early = sorted(
            {
                f"{SHORT[m]}: {stop_reason(r['message'])}"
                for runs in self.runs
                for m, r in runs[proto].items()
                if r["iterations"] < self.config.max_iter
            }
        )
        stops = (
            f"Runs that stopped before {self.config.max_iter} iterations, and why: "
            + "; ".join(early)
            + "."
            if early
            else f"Every run took all {self.config.max_iter} iterations."
        )
        return [
            f"## {protocol_title(proto, self.config)}",
            f"Every cell lists seeds {seeds} in order (true NLL of Eq. 3 of each objective's "
            "iterates).",
            table,
            stops,
            "Values at the direct run's final weights (the order we find: h <= l~ <= l <= "
            "replacement):",
            markdown_table(["quantity", "value (per seed)"], gap_rows),
            verdicts,
        ]

    def to_markdown(self) -> str:
        c, w = self.config, self.world
        parts = [
            "# nav2d: paper 000 Sec. 5.1 / Fig. 2 (Gibbs IOC vs convex approximations)",
            f"{c.size}x{c.size} 8-connected grid with a central obstacle, {len(w.examples)} "
            f"demonstrations from one start to one goal along several routes (seed {c.seed}: "
            f"{w.n_decisions} decisions), {c.n_rbf} random RBF features + a constant, no "
            f"regularisation, from w = 1, up to {c.max_iter} iterations on each objective, seeds "
            f"{', '.join(map(str, c.seeds))} (each draws its own world). The NLL is the true "
            "Eq. 3 NLL, summed over decisions; the uniform policy's NLL is "
            + " / ".join(f"{u:.4g}" for u in self.summary["uniform_policy_nll"])
            + ".",
        ]
        for proto in PROTOCOLS:
            parts += self._protocol_markdown(proto)
        parts.append(
            "The paper gives Fig. 2 as a plot only (no numbers); its claims are qualitative. "
            "Every 'holds?' above comes from the stated rule (hioc.verdicts) applied to the "
            "numbers beside it: 'tie' means no method beat the others by the rule, 'on k of n "
            "seeds' that a per-seed claim held on some seeds only."
        )
        return "\n\n".join(parts)

    def figures(self, out_dir: Path) -> list[Path]:
        from hioc.experiments.nav2d_figures import draw_all

        return draw_all(self, Path(out_dir))


def run(config: Config | None = None, *, progress: bool = True) -> Nav2DResult:
    """Run the Sec. 5.1 experiment on every seed under both step rules and decide the claims."""
    from hioc._progress import progress as progress_iter

    config = Config() if config is None else config
    worlds, all_runs, summaries, uniform = [], [], {p: [] for p in PROTOCOLS}, []
    jobs = [(p, m) for p in PROTOCOLS for m in METHODS]
    for seed in config.seeds:
        world = build_world(config, seed)
        data = hioc.DecisionSet([hioc.Demonstration(world.graph, p) for p in world.examples])
        runs: dict[str, dict[str, Any]] = {p: {} for p in PROTOCOLS}
        for p, m in progress_iter(jobs, desc=f"nav2d seed {seed}", enabled=progress):
            runs[p][m] = _optimise(data, m, p, config)
        for p in PROTOCOLS:
            summaries[p].append(_summarise_seed(data, runs[p], config))
        worlds.append(world)
        all_runs.append(runs)
        uniform.append(float(data.log_n_actions.sum()))
    summary = {
        "uniform_policy_nll": uniform,
        "protocols": {
            p: {
                "per_seed": summaries[p],
                "verdicts": [v.to_dict() for v in _verdicts(summaries[p], config)],
            }
            for p in PROTOCOLS
        },
    }
    return Nav2DResult(config, worlds, all_runs, summary)
