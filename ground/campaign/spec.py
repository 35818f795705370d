"""Campaign specification: a TOML file read into a checked `CampaignSpec`.

    [campaign]
    name = "sim3-robustness"
    scenario = "paper-sim3"      # in-process closed loop; or  mission = "FILE" (the real processes)
    variant = "NTSM+DOB"         # scenario runs: "NTSM" (observers off) or "NTSM+DOB"
    duration_s = 20.0            # simulated s of each run
    runs = 1000                  # random draws (per point of the grid, when there is one)
    seed = 1                     # master seed: the draws and every run's own seed come from it
    sampler = "random"           # "random" (independent draws) or "lhs" (Latin hypercube, scipy.stats.qmc)
    force_target_n = 4.0         # contact-force target for the analysis, N (optional)

    [vary]                       # quantity = distribution
    "sim.body.mass_kg" = { uniform = [-0.1, 0.1], relative = true }    # default x (1 + U(-0.1, 0.1))
    "sim.disturbance.gust_peak_w_m_s[0]" = { normal = [0.0, 1.0] }    # mean, standard deviation
    "param.NTSM_X_LAM" = { loguniform = [2.0, 20.0] }
    "param.DOB_EN" = { grid = [0, 1] }
    "sensors" = { grid = ["ideal"] }
    "seed" = { grid = [1, 2, 3] }                                      # else each run's seed is derived

    [metrics]                    # label = path in `ground log analyze --json` output
    force_rms_n = "contact.after_transient.rms_n"

    [pass]                       # label = { max = .. } and/or { min = .. }: every criterion must hold
    force_rms_n = { max = 0.2 }

Quantities: `sim.SECTION.KEY` (any simulator configuration key, `[i]` for one element of a vector),
`param.NAME` (any flight-stack parameter), `seed`, `sensors`. Distributions: `grid = [values]`,
`uniform = [low, high]`, `normal = [mean, std]` (optional `clip = [low, high]`), `loguniform = [low, high]`
(low > 0); `relative = true` scales the simulator's or the parameter's default by (1 + draw).

Every problem (TOML syntax, an unknown key or quantity, an empty range or grid, a distribution that can give
NaN, a metric path `log analyze` does not give) raises `SpecError` naming the file and line, before any run.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field

CAMPAIGN_KEYS = {
    "name", "scenario", "mission", "variant", "duration_s", "runs", "seed", "sampler", "force_target_n",
}  # fmt: skip
DIST_KINDS = ("grid", "uniform", "normal", "loguniform")
DIST_OPTIONS = {"relative", "clip"}
SAMPLERS = ("random", "lhs")
SCENARIOS = ("hover", "paper-sim1", "paper-sim2", "paper-sim3")
VARIANTS = ("NTSM", "NTSM+DOB")
DEFAULT_FORCE_TARGET_N = {"paper-sim3": 4.0}  # flightstack.scenarios.SIM3_FORCE_N, for the analysis
SECTIONS = ("campaign", "vary", "metrics", "pass", "tune")
TUNE_KEYS = {"gains", "cost", "draws", "max_evals", "method"}


class SpecError(ValueError):
    """A campaign specification that cannot run; the message names the file and line."""


@dataclass(frozen=True)
class Quantity:
    """One varied input. kind: one of DIST_KINDS; args: the distribution's numbers (grid: its values)."""

    name: str  # "sim.body.mass_kg", "param.NTSM_X_LAM", "seed", "sensors"
    kind: str
    args: tuple
    relative: bool = False
    clip: tuple[float, float] | None = None
    line: int = 0
    default: object = None  # the simulator's or parameter's default (for relative = true)

    @property
    def continuous(self) -> bool:
        return self.kind != "grid"


@dataclass(frozen=True)
class Criterion:
    metric: str
    min: float | None = None
    max: float | None = None
    line: int = 0

    def holds(self, value: float) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    def margin(self, value: float) -> float:
        """How far inside the bounds (>= 0 holds), in the metric's unit; -inf for a missing value."""
        if value is None or not math.isfinite(value):
            return -math.inf
        m = math.inf
        if self.min is not None:
            m = min(m, value - self.min)
        if self.max is not None:
            m = min(m, self.max - value)
        return m


@dataclass(frozen=True)
class TuneSpec:
    gains: dict[str, tuple[float, float]]  # parameter -> (low, high)
    cost: dict[str, float]  # metric label -> weight (cost = sum weight * mean over the draws)
    draws: int = 8
    max_evals: int = 40
    method: str = "Powell"
    line: int = 0


@dataclass(frozen=True)
class CampaignSpec:
    path: str
    text: str
    name: str
    kind: str  # "scenario" | "mission"
    target: str  # scenario name or mission file
    variant: str
    duration_s: float
    runs: int
    seed: int
    sampler: str
    force_target_n: float | None
    quantities: tuple[Quantity, ...]
    metrics: dict[str, str]  # label -> analysis path
    criteria: tuple[Criterion, ...]
    tune: TuneSpec | None = None
    lines: dict[str, int] = field(default_factory=dict)

    @property
    def digest(self) -> str:
        """Identity of the campaign (its text): a results folder belongs to one spec."""
        return hashlib.sha256(self.text.encode()).hexdigest()[:16]

    def where(self, key: str) -> str:
        return f"{self.path}:{self.lines.get(key, 0)}"


# ------------------------------------------------------------------------------------------------------
# line numbers (tomllib gives none): the line where a key or table is written


def _key_re(key: str) -> re.Pattern:
    k = re.escape(key)
    return re.compile(rf'^\s*(?:"{k}"|\'{k}\'|{k})\s*=')


def _line_index(text: str) -> dict[str, int]:
    """'section.key' -> line (1-based) of each key, 'section' -> line of its table header."""
    out: dict[str, int] = {}
    section = ""
    hdr = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]\s*(#.*)?$")
    kv = re.compile(r"""^\s*("([^"]+)"|'([^']+)'|([A-Za-z0-9_.\-\[\]]+))\s*=""")
    for i, raw in enumerate(text.splitlines(), start=1):
        m = hdr.match(raw)
        if m:
            section = m.group(1).replace('"', "").replace("'", "").strip()
            out.setdefault(section, i)
            continue
        m = kv.match(raw)
        if m:
            key = m.group(2) or m.group(3) or m.group(4)
            out.setdefault(f"{section}.{key}" if section else key, i)
    return out


# ------------------------------------------------------------------------------------------------------


def load_spec(path: str, known_sim: dict | None = None, known_params: dict | None = None,
              metric_paths: set[str] | None = None) -> CampaignSpec:  # fmt: skip
    """Read and check a campaign file. known_sim / known_params: every simulator key and parameter with its
    default (from the runner); metric_paths: the numeric paths `log analyze` gives. Raises SpecError."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the campaign file: {exc.strerror or exc}") from exc
    return parse_spec(text, path, known_sim, known_params, metric_paths)


def parse_spec(text: str, path: str = "<spec>", known_sim: dict | None = None, known_params: dict | None = None,
               metric_paths: set[str] | None = None) -> CampaignSpec:  # fmt: skip
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SpecError(f"{path}:{m.group(1) if m else '?'}: not valid TOML: {exc}") from exc
    lines = _line_index(text)

    def err(key: str, msg: str) -> SpecError:
        return SpecError(f"{path}:{lines.get(key, lines.get(key.rsplit('.', 1)[0], 0))}: {msg}")

    for sec in raw:
        if sec not in SECTIONS:
            raise err(sec, f"unknown section [{sec}] (known: {', '.join(SECTIONS)})")
    c = raw.get("campaign")
    if not isinstance(c, dict):
        raise SpecError(f"{path}:1: missing [campaign] table")
    for k in c:
        if k not in CAMPAIGN_KEYS:
            raise err(f"campaign.{k}", f"unknown key 'campaign.{k}' (known: {', '.join(sorted(CAMPAIGN_KEYS))})")
    if ("scenario" in c) == ("mission" in c):
        raise err("campaign", "give exactly one of campaign.scenario and campaign.mission")
    if "scenario" in c:
        kind, target = "scenario", c["scenario"]
        if target not in SCENARIOS:
            raise err("campaign.scenario", f"unknown scenario {target!r} (known: {', '.join(SCENARIOS)})")
    else:
        kind, target = "mission", c["mission"]
        if not isinstance(target, str) or not target:
            raise err("campaign.mission", "campaign.mission must be a file name")
        target = _find_mission(target, path)
        if target is None:
            raise err("campaign.mission", f"mission file {c['mission']!r} not found (looked beside the spec, in "
                      "the current folder and in the checkout)")  # fmt: skip
    variant = c.get("variant", "NTSM+DOB")
    if variant not in VARIANTS:
        raise err("campaign.variant", f"unknown variant {variant!r} (known: {', '.join(VARIANTS)})")
    duration = _number(c.get("duration_s", 20.0), err, "campaign.duration_s")
    if not 0 < duration <= 3600:
        raise err("campaign.duration_s", f"campaign.duration_s must be in (0, 3600] s, got {duration}")
    runs = c.get("runs", 1)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise err("campaign.runs", f"campaign.runs must be a whole number >= 1, got {runs!r}")
    seed = c.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise err("campaign.seed", f"campaign.seed must be a whole number >= 0, got {seed!r}")
    sampler = c.get("sampler", "random")
    if sampler not in SAMPLERS:
        raise err("campaign.sampler", f"unknown sampler {sampler!r} (known: {', '.join(SAMPLERS)})")
    ft = c.get("force_target_n", DEFAULT_FORCE_TARGET_N.get(target) if kind == "scenario" else None)
    if ft is not None:
        ft = _number(ft, err, "campaign.force_target_n")

    quantities = []
    vary = raw.get("vary", {})
    if not isinstance(vary, dict):
        raise err("vary", "[vary] must be a table")
    for name, d in vary.items():
        quantities.append(_quantity(name, d, err, lines.get(f"vary.{name}", lines.get("vary", 0)),
                                    known_sim, known_params))  # fmt: skip

    metrics = raw.get("metrics", {})
    if not isinstance(metrics, dict):
        raise err("metrics", "[metrics] must be a table of label = \"analysis path\"")
    for label, p in metrics.items():
        if not isinstance(p, str):
            raise err(f"metrics.{label}", f"metric {label!r}: give the path in `log analyze --json`, e.g. "
                      "\"tracking.axes.x.window.rms_m\"")  # fmt: skip
        if metric_paths is not None and p not in metric_paths:
            near = sorted(x for x in metric_paths if x.split(".")[0] == p.split(".")[0])[:8]
            raise err(f"metrics.{label}", f"metric {label!r}: `log analyze` gives no number at {p!r}"
                      + (f" (e.g. {', '.join(near)})" if near else ""))  # fmt: skip
    criteria = []
    for label, b in raw.get("pass", {}).items():
        key = f"pass.{label}"
        if label not in metrics:
            raise err(key, f"pass criterion {label!r} names no metric of [metrics]")
        if not isinstance(b, dict) or not b or set(b) - {"min", "max"}:
            raise err(key, f"pass criterion {label!r}: give {{ min = .. }} and/or {{ max = .. }}")
        lo = _number(b["min"], err, key) if "min" in b else None
        hi = _number(b["max"], err, key) if "max" in b else None
        if lo is not None and hi is not None and lo > hi:
            raise err(key, f"pass criterion {label!r}: empty range, min {lo} > max {hi}")
        criteria.append(Criterion(label, lo, hi, lines.get(key, 0)))

    tune = _tune(raw.get("tune"), err, lines, metrics, known_params)
    return CampaignSpec(
        path=path, text=text, name=str(c.get("name", "campaign")), kind=kind, target=target, variant=variant,
        duration_s=duration, runs=runs, seed=seed, sampler=sampler, force_target_n=ft,
        quantities=tuple(quantities), metrics=dict(metrics), criteria=tuple(criteria), tune=tune, lines=lines,
    )  # fmt: skip


CHECKOUT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _find_mission(name: str, spec_path: str) -> str | None:
    """A mission file's absolute path: as given, else beside the spec, in the current folder, in the
    checkout (so that the copy of the spec in a results folder finds the same file)."""
    if os.path.isabs(name):
        return name if os.path.isfile(name) else None
    for base in (os.path.dirname(os.path.abspath(spec_path)), os.getcwd(), CHECKOUT):
        p = os.path.join(base, name)
        if os.path.isfile(p):
            return os.path.abspath(p)
    return None


def _number(v, err, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise err(key, f"{key}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise err(key, f"{key}: {v} is not a finite number")
    return v


def _quantity(name: str, d, err, line: int, known_sim, known_params) -> Quantity:
    key = f"vary.{name}"
    default = None
    if name.startswith("sim."):
        sim_key = name[4:]
        base = sim_key.split("[")[0]
        if known_sim is not None:
            if base not in known_sim:
                raise err(key, f"unknown simulator key {base!r} in quantity {name!r}")
            default = known_sim[base]
            if "[" in sim_key:
                m = re.fullmatch(r"[\w.]+\[(\d+)\]", sim_key)
                if not m or not isinstance(default, list) or int(m.group(1)) >= len(default):
                    raise err(key, f"quantity {name!r}: {base} has no element {sim_key[len(base):]}")
                default = default[int(m.group(1))]
    elif name.startswith("param."):
        if known_params is not None:
            if name[6:] not in known_params:
                raise err(key, f"unknown flight-stack parameter {name[6:]!r} in quantity {name!r}")
            default = known_params[name[6:]]
    elif name not in ("seed", "sensors"):
        raise err(key, f"unknown quantity {name!r}: use sim.SECTION.KEY, param.NAME, seed or sensors")
    if not isinstance(d, dict):
        raise err(key, f"quantity {name!r}: give a distribution, e.g. {{ uniform = [low, high] }}")
    kinds = [k for k in d if k in DIST_KINDS]
    extra = set(d) - set(DIST_KINDS) - DIST_OPTIONS
    if extra:
        raise err(key, f"quantity {name!r}: unknown key {sorted(extra)[0]!r} "
                  f"(distributions: {', '.join(DIST_KINDS)}; options: relative, clip)")  # fmt: skip
    if len(kinds) != 1:
        raise err(key, f"quantity {name!r}: give exactly one of {', '.join(DIST_KINDS)}")
    kind = kinds[0]
    args = d[kind]
    relative = bool(d.get("relative", False))
    if relative and default is None:
        raise err(key, f"quantity {name!r}: relative = true needs a simulator key or a parameter")
    if relative and not isinstance(default, int | float):
        raise err(key, f"quantity {name!r}: relative = true needs a numeric default")
    if kind == "grid":
        if not isinstance(args, list) or not args:
            raise err(key, f"quantity {name!r}: empty grid")
        for v in args:
            if isinstance(v, float) and not math.isfinite(v):
                raise err(key, f"quantity {name!r}: grid value {v} is not finite")
        if name == "seed" and not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in args):
            raise err(key, "quantity 'seed': grid values must be whole numbers >= 0")
        if name == "sensors" and not all(isinstance(v, str) for v in args):
            raise err(key, "quantity 'sensors': grid values are profile names, e.g. \"ideal\"")
        if "clip" in d:
            raise err(key, f"quantity {name!r}: clip applies to normal distributions only")
        return Quantity(name, kind, tuple(args), relative, None, line, default)
    if name in ("seed", "sensors"):
        raise err(key, f"quantity {name!r} takes a grid only")
    if not isinstance(args, list) or len(args) != 2:
        what = "mean, std" if kind == "normal" else "low, high"
        raise err(key, f"quantity {name!r}: {kind} takes two numbers [{what}]")
    a, b = (_number(x, err, key) for x in args)
    clip = None
    if kind == "normal":
        if not b > 0:
            raise err(key, f"quantity {name!r}: normal standard deviation must be > 0, got {b} "
                      "(<= 0 gives NaN)")  # fmt: skip
        if "clip" in d:
            cl = d["clip"]
            if not isinstance(cl, list) or len(cl) != 2:
                raise err(key, f"quantity {name!r}: clip = [low, high]")
            clip = tuple(_number(x, err, key) for x in cl)
            if not clip[0] < clip[1]:
                raise err(key, f"quantity {name!r}: empty clip range [{clip[0]}, {clip[1]}]")
    else:
        if "clip" in d:
            raise err(key, f"quantity {name!r}: clip applies to normal distributions only")
        if not a < b:
            raise err(key, f"quantity {name!r}: empty range [{a}, {b}] (low must be < high)")
        if kind == "loguniform" and not a > 0:
            raise err(key, f"quantity {name!r}: log-uniform needs low > 0, got {a} (log of {a} is NaN or -inf)")
    return Quantity(name, kind, (a, b), relative, clip, line, default)


def _tune(t, err, lines, metrics, known_params) -> TuneSpec | None:
    if t is None:
        return None
    if not isinstance(t, dict):
        raise err("tune", "[tune] must be a table")
    for k in t:
        if k not in TUNE_KEYS:
            raise err(f"tune.{k}", f"unknown key 'tune.{k}' (known: {', '.join(sorted(TUNE_KEYS))})")
    gains = {}
    for name, b in (t.get("gains") or {}).items():
        key = f"tune.gains.{name}" if f"tune.gains.{name}" in lines else "tune.gains"
        if known_params is not None and name not in known_params:
            raise err(key, f"tune: unknown flight-stack parameter {name!r}")
        if not isinstance(b, list) or len(b) != 2:
            raise err(key, f"tune: gain {name!r} takes [low, high]")
        lo, hi = (_number(x, err, key) for x in b)
        if not lo < hi:
            raise err(key, f"tune: gain {name!r}: empty range [{lo}, {hi}]")
        gains[name] = (lo, hi)
    if not gains:
        raise err("tune", "tune: give gains = { NAME = [low, high], ... }")
    cost = {}
    for label, w in (t.get("cost") or {}).items():
        key = f"tune.cost.{label}" if f"tune.cost.{label}" in lines else "tune.cost"
        if label not in metrics:
            raise err(key, f"tune: cost term {label!r} names no metric of [metrics]")
        cost[label] = _number(w, err, key)
    if not cost:
        raise err("tune", "tune: give cost = { METRIC_LABEL = weight, ... }")
    draws = t.get("draws", 8)
    if not isinstance(draws, int) or draws < 1:
        raise err("tune.draws", f"tune.draws must be a whole number >= 1, got {draws!r}")
    max_evals = t.get("max_evals", 40)
    if not isinstance(max_evals, int) or max_evals < 1:
        raise err("tune.max_evals", f"tune.max_evals must be a whole number >= 1, got {max_evals!r}")
    method = t.get("method", "Powell")
    if method not in ("Powell", "Nelder-Mead"):
        raise err("tune.method", f"tune.method: 'Powell' or 'Nelder-Mead', got {method!r}")
    return TuneSpec(gains, cost, draws, max_evals, method, lines.get("tune", 0))
