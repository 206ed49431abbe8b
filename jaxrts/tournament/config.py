"""The tournament's JSON config, validated before any game runs.

A config names the maps, the agents, the number of games per matchup (even: the two agents swap
seats game by game), the cycle limit of each map (thesis Table 6.1 by default), deterministic or
stochastic action sampling, the seed, the output directory and optional trace saving:

```json
{
  "name": "bots-8x8-16x16",
  "maps": ["maps/8x8/basesWorkers8x8A.xml", "maps/16x16/basesWorkers16x16A.xml"],
  "agents": ["WorkerRush", "LightRush",
             {"name": "ppo", "type": "checkpoint", "path": "runs/ppo/checkpoints/final"},
             {"name": "CoacAI", "type": "java", "bot": "CoacAI"}],
  "games_per_matchup": 10,
  "max_cycles": {"basesWorkers8x8A": 3000},
  "sampling": "deterministic",
  "seed": 0,
  "output_dir": "runs/tournament/bots",
  "save_traces": false,
  "batch": "map"
}
```

An agent is a string (a registered JAX bot; `"java:<bot>"` for a Java bot) or an object with
`type` one of `"jax"` (field `bot`, default the name), `"checkpoint"` (field `path`: a directory
holding the training run's `config.json`) or `"java"` (field `bot`). `load_config` refuses an
unknown field, map or agent, an odd or non-positive game count, a duplicate agent name or a missing
checkpoint, with a `ConfigError` that names the field (`agents[2].path`, `maps[1]`, ...).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Sequence

from jaxrts.tournament import metrics

__all__ = ["AgentSpec", "ConfigError", "TournamentConfig", "load_config", "config_from_dict",
           "map_stem"]

AGENT_TYPES = ("jax", "checkpoint", "java")
SAMPLING = ("deterministic", "stochastic")


class ConfigError(ValueError):
    """An invalid tournament config; the message starts with the offending field."""


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """One tournament entrant. `name`: its unique display name; `type`: jax | checkpoint | java;
    `bot`: the JAX or Java bot's name; `path`: the checkpoint directory."""

    name: str
    type: str
    bot: str | None = None
    path: str | None = None

    def to_dict(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclasses.dataclass(frozen=True)
class TournamentConfig:
    """A validated tournament config (see the module docstring for the JSON form)."""

    maps: tuple[str, ...]
    agents: tuple[AgentSpec, ...]
    games_per_matchup: int = 10
    max_cycles: dict = dataclasses.field(default_factory=dict)  # map stem -> cycles
    sampling: str = "deterministic"
    seed: int = 0
    output_dir: str = "runs/tournament"
    save_traces: bool = False
    name: str = "tournament"
    utt_version: int = 1
    chunk_steps: int = 500
    # "map": all of a map's games in one vmapped batch; "matchup": one batch per matchup and
    # seat order (fewer wasted steps per game, more batches).
    batch: str = "map"
    # Games of a batch played at once (0: all of them); the others wait in the batch's queue and
    # take a lane when a game ends (the results do not depend on it).
    lanes: int = 8
    # Play one game per seat order of a pair of deterministic agents and record it for each of
    # the matchup's games with those seats (they are the same game).
    dedupe_deterministic: bool = True
    alpha: float = metrics.DEFAULT_ALPHA
    m: int = metrics.DEFAULT_M
    alpha_sweep: tuple[float, ...] = metrics.DEFAULT_ALPHA_SWEEP
    # Java mode only: compare the JAX mirror with the Java game every this many cycles (0: never).
    java_check_every: int = 100
    # Compile the game loops with `jaxrts.compile_options.FAST_COMPILE` (a fraction of the compile
    # time, slower cycles): for short tournaments such as smoke runs and tests. The results are
    # as deterministic; a network agent's float sums may round differently from the default's.
    xla_fast_compile: bool = False

    @property
    def agent_names(self) -> list[str]:
        return [a.name for a in self.agents]

    def cycles_for(self, map_path: str) -> int:
        """The cycle limit of a map: the config's override, else Table 6.1, else gym's 2000."""
        from jaxrts.env.maps import map_max_cycles

        stem = map_stem(map_path)
        return int(self.max_cycles.get(stem, map_max_cycles(stem)))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["agents"] = [a.to_dict() for a in self.agents]
        d["maps"] = list(self.maps)
        d["alpha_sweep"] = list(self.alpha_sweep)
        return d


def map_stem(map_path: str) -> str:
    """`maps/8x8/basesWorkers8x8A.xml` -> `basesWorkers8x8A` (the key of Table 6.1)."""
    name = Path(map_path).name
    return name[:-4] if name.endswith(".xml") else name


_FIELDS = {f.name for f in dataclasses.fields(TournamentConfig)}


def _fail(field: str, msg: str):
    raise ConfigError(f"{field}: {msg}")


def _agent(i: int, raw: Any, known_jax: Sequence[str] | None,
           known_java: Sequence[str] | None, base: Path) -> AgentSpec:
    where = f"agents[{i}]"
    if isinstance(raw, str):
        if raw.startswith("java:"):
            raw = {"name": raw[5:], "type": "java", "bot": raw[5:]}
        else:
            raw = {"name": raw, "type": "jax", "bot": raw}
    if not isinstance(raw, dict):
        _fail(where, f"an agent is a bot name or an object, got {raw!r}")
    unknown = set(raw) - {"name", "type", "bot", "path"}
    if unknown:
        _fail(f"{where}.{sorted(unknown)[0]}", "unknown field (allowed: name, type, bot, path)")
    typ = raw.get("type", "jax")
    if typ not in AGENT_TYPES:
        _fail(f"{where}.type", f"{typ!r} is not one of {', '.join(AGENT_TYPES)}")
    name = raw.get("name") or raw.get("bot") or (Path(raw["path"]).name if raw.get("path")
                                                 else None)
    if not isinstance(name, str) or not name or "," in name:
        _fail(f"{where}.name", f"a non-empty name without commas is needed, got {name!r}")
    if typ == "checkpoint":
        path = raw.get("path")
        if not isinstance(path, str) or not path:
            _fail(f"{where}.path", "a checkpoint agent needs the checkpoint directory")
        p = Path(path)
        if not p.is_absolute():
            p = (base / p) if (base / p).exists() else p
        if not p.exists():
            _fail(f"{where}.path", f"checkpoint {path!r} does not exist")
        from jaxrts.train.checkpoint import run_config_file  # noqa: PLC0415 - keeps config jax-free

        if run_config_file(p) is None:
            _fail(f"{where}.path", f"checkpoint {path!r} has no config.json (it tells the "
                                   "architecture and the observation): name a training run's "
                                   "directory or one of its checkpoints/update_<n> folders")
        return AgentSpec(name=name, type=typ, path=str(p))
    bot = raw.get("bot", name)
    if not isinstance(bot, str):
        _fail(f"{where}.bot", f"a bot name is needed, got {bot!r}")
    if raw.get("path") is not None:
        _fail(f"{where}.path", f"only checkpoint agents have a path ({typ} agent)")
    known = known_jax if typ == "jax" else known_java
    if known is not None and bot not in known:  # an exact name first (gym's "randomAI" is
        lower = {k.lower(): k for k in known}   # not Java's "RandomAI"), then any case
        if bot.lower() not in lower:
            _fail(f"{where}.bot", f"unknown {typ} bot {bot!r}; known: {', '.join(known)}")
        bot = lower[bot.lower()]
    return AgentSpec(name=name, type=typ, bot=bot)


def config_from_dict(raw: dict, base_dir: str | Path = ".", *,
                     known_jax: Sequence[str] | None = None,
                     known_java: Sequence[str] | None = None) -> TournamentConfig:
    """Validate a config dict. `known_jax` / `known_java`: the bot names to accept (default: the
    JAX registry's and the Java oracle's lists). Relative checkpoint paths are looked up
    relative to `base_dir` (the config file's folder) first, then the current directory."""
    from jaxrts.env.maps import MapError, parse_map, resolve_map_path

    if not isinstance(raw, dict):
        _fail("config", f"a JSON object is needed, got {type(raw).__name__}")
    unknown = set(raw) - _FIELDS
    if unknown:
        _fail(sorted(unknown)[0], f"unknown field (allowed: {', '.join(sorted(_FIELDS))})")
    if known_jax is None:
        from jaxrts.tournament.agents import jax_bot_names

        known_jax = jax_bot_names()
    if known_java is None:
        from jaxrts.tournament.agents import java_bot_names

        known_java = java_bot_names()
    base = Path(base_dir)

    maps = raw.get("maps")
    if not isinstance(maps, list) or not maps:
        _fail("maps", "a non-empty list of map files is needed")
    for i, m in enumerate(maps):
        if not isinstance(m, str):
            _fail(f"maps[{i}]", f"a map path is needed, got {m!r}")
        try:
            parse_map(resolve_map_path(m))
        except (MapError, FileNotFoundError, OSError) as e:
            _fail(f"maps[{i}]", f"unknown or unreadable map {m!r} ({e})")
    if len({map_stem(m) for m in maps}) != len(maps):
        _fail("maps", "two maps share a file name (results are keyed by it)")

    agents_raw = raw.get("agents")
    if not isinstance(agents_raw, list) or len(agents_raw) < 2:
        _fail("agents", "a list of at least two agents is needed")
    agents = [_agent(i, a, known_jax, known_java, base) for i, a in enumerate(agents_raw)]
    seen = {}
    for i, a in enumerate(agents):
        if a.name in seen:
            _fail(f"agents[{i}].name", f"duplicate agent name {a.name!r} (also agents[{seen[a.name]}])")
        seen[a.name] = i

    kw: dict[str, Any] = {}
    g = raw.get("games_per_matchup", 10)
    if isinstance(g, bool) or not isinstance(g, int) or g <= 0 or g % 2:
        _fail("games_per_matchup", f"a positive even number is needed (the sides alternate), "
                                   f"got {g!r}")
    kw["games_per_matchup"] = g
    mc = raw.get("max_cycles", {})
    if not isinstance(mc, dict):
        _fail("max_cycles", "an object {map name: cycles} is needed")
    stems = {map_stem(m) for m in maps}
    for k, v in mc.items():
        if map_stem(k) not in stems:
            _fail(f"max_cycles.{k}", f"not one of the tournament's maps ({', '.join(sorted(stems))})")
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            _fail(f"max_cycles.{k}", f"a positive number of cycles is needed, got {v!r}")
    kw["max_cycles"] = {map_stem(k): v for k, v in mc.items()}
    s = raw.get("sampling", "deterministic")
    if s not in SAMPLING:
        _fail("sampling", f"{s!r} is not one of {', '.join(SAMPLING)}")
    kw["sampling"] = s
    for field, default in (("seed", 0), ("utt_version", 1), ("chunk_steps", 500), ("m", 50),
                           ("java_check_every", 100), ("lanes", 8)):
        v = raw.get(field, default)
        if isinstance(v, bool) or not isinstance(v, int):
            _fail(field, f"an integer is needed, got {v!r}")
        kw[field] = v
    if kw["utt_version"] not in (1, 2):
        _fail("utt_version", f"1 or 2, got {kw['utt_version']}")
    if kw["chunk_steps"] <= 0:
        _fail("chunk_steps", f"a positive number of steps is needed, got {kw['chunk_steps']}")
    if kw["lanes"] < 0:
        _fail("lanes", f">= 0 is needed (0: every game of a batch at once), got {kw['lanes']}")
    if kw["m"] < 2:
        _fail("m", f"the population size must be >= 2, got {kw['m']}")
    if kw["java_check_every"] < 0:
        _fail("java_check_every", f">= 0 is needed, got {kw['java_check_every']}")
    a = raw.get("alpha", metrics.DEFAULT_ALPHA)
    if isinstance(a, bool) or not isinstance(a, (int, float)) or a < 0:
        _fail("alpha", f"a number >= 0 is needed, got {a!r}")
    kw["alpha"] = float(a)
    sweep = raw.get("alpha_sweep", list(metrics.DEFAULT_ALPHA_SWEEP))
    if (not isinstance(sweep, list) or not sweep
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0 for x in sweep)):
        _fail("alpha_sweep", f"a non-empty list of numbers >= 0 is needed, got {sweep!r}")
    kw["alpha_sweep"] = tuple(float(x) for x in sweep)
    b = raw.get("batch", "map")
    if b not in ("map", "matchup"):
        _fail("batch", f"{b!r} is not one of map, matchup")
    kw["batch"] = b
    for field, default in (("save_traces", False), ("dedupe_deterministic", True),
                           ("xla_fast_compile", False)):
        v = raw.get(field, default)
        if not isinstance(v, bool):
            _fail(field, f"true or false, got {v!r}")
        kw[field] = v
    for field in ("output_dir", "name"):
        v = raw.get(field, "runs/tournament" if field == "output_dir" else "tournament")
        if not isinstance(v, str) or not v:
            _fail(field, f"a non-empty string is needed, got {v!r}")
        kw[field] = v
    return TournamentConfig(maps=tuple(maps), agents=tuple(agents), **kw)


def load_config(path: str | Path, **overrides) -> TournamentConfig:
    """Read and validate a tournament config file (`overrides` replace top-level fields)."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config: {path} does not exist") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"config: {path} is not valid JSON ({e})") from None
    if isinstance(raw, dict):
        raw.update({k: v for k, v in overrides.items() if v is not None})
    return config_from_dict(raw, base_dir=path.parent)
