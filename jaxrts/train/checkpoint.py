"""Checkpoints of a whole training run (orbax), refused rather than half-loaded when wrong.

A checkpoint is a directory `run_dir/checkpoints/update_<n>/` holding
- `state/`: the leaves of the `RunnerState` pytree (network parameters, optimiser state, env and
  bot states, running episode accumulators, MCW windows, PRNG key, update counter), saved by
  orbax's `StandardCheckpointer` as a flat `{index: array}` dict (flat, so empty sub-trees such as
  a stateless bot's `()` memory and any pytree node type survive);
- `meta.json`, written last (its presence marks a finished checkpoint): a format version, the
  run's full config, the leaf spec (tree path, shape, dtype of every leaf), host-side state (e.g.
  logging counters), and the SHA-256 of every file under `state/`.

`restore` checks, before it reads a single array: that `meta.json` parses and has the expected
format; that the saved config agrees with the running one on every field that shapes the
compiled program or its results (`RESUME_FREE_FIELDS` may differ); that the leaf spec equals the
template's (same paths, shapes, dtypes); and that every file's checksum matches. Then orbax
restores all leaves, which are checked once more against the template, and only then is the
`RunnerState` assembled. Any failure raises `CheckpointError` naming the checkpoint and what is
wrong (`CorruptCheckpointError` when its files are damaged or incomplete); no partially
restored state is ever returned, and a state with a non-finite floating-point leaf is refused,
naming the leaf. The checkpoint also records the SHA-256 of the run's map files: a run is not
resumed against another file of the same name.

`restore_latest` is `--resume`: it restores the newest checkpoint and, when that one is corrupt
or incomplete (a crash during a save, a truncated file), renames it `update_<n>.corrupt-<k>` and
falls back to the next newest intact one, saying which and why; so a bad checkpoint costs one
checkpoint, not the run.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxrts.train.config import TrainConfig, from_dict, map_digests, to_dict

FORMAT = "jaxrts-train-checkpoint/1"
META_FILE = "meta.json"
STATE_DIR = "state"
PREFIX = "update_"

# Fields that may change between the interrupted run and its resumption without changing what
# the compiled updates compute: naming, host-loop cadence, evaluation and output settings.
RESUME_FREE_FIELDS = frozenset({
    "exp_name", "run_dir", "resume", "updates_per_chunk", "eval_interval", "eval_games",
    "final_eval_games", "eval_bots", "eval_deterministic", "replay_gif",
})


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be restored; the message names the checkpoint and the problem."""


class CorruptCheckpointError(CheckpointError):
    """A checkpoint whose files are damaged or incomplete (not one of another run or version)."""


_NAME = re.compile(re.escape(PREFIX) + r"[0-9]+")


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def leaf_spec(tree) -> list[list]:
    """`[tree path, shape, dtype]` of every leaf: the layout a checkpoint must match."""
    paths_leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [[jax.tree_util.keystr(p), [int(d) for d in _shape(x)], str(_dtype(x))] for p, x in paths_leaves]


def _shape(x):
    return tuple(x.shape) if hasattr(x, "shape") else np.shape(x)


def _dtype(x):
    return np.dtype(x.dtype) if hasattr(x, "dtype") else np.asarray(x).dtype


def _checksums(root: Path) -> dict[str, str]:
    out = {}
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        out[str(f.relative_to(root))] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def corrupt_files(path: str | Path, meta: dict) -> list[str]:
    """Files under checkpoint `path`'s `state/` that are missing, extra, or whose SHA-256
    differs from the one `meta.json` recorded (empty: the files are intact)."""
    state_dir = Path(path) / STATE_DIR
    sums = _checksums(state_dir) if state_dir.is_dir() else {}
    saved = meta["checksums"]
    return sorted(set(sums) ^ set(saved)) + sorted(k for k in set(sums) & set(saved) if sums[k] != saved[k])


def run_config_file(path: str | Path) -> Path | None:
    """The training run's `config.json` for `path`: a run directory's own or, for one checkpoint
    of a run (`<run>/checkpoints/update_<n>/`, which holds meta.json), its run's; None if neither."""
    path = Path(path)
    if (path / "config.json").is_file():
        return path / "config.json"
    if (path / META_FILE).is_file() and (path.parent.parent / "config.json").is_file():
        return path.parent.parent / "config.json"
    return None


def check_maps(where: str, recorded: list | None, config: TrainConfig) -> None:
    """Refuse a run whose recorded map files (`map_digests` at save time) differ from the files
    its map names resolve to now. Checkpoints written before maps were recorded pass."""
    if not recorded:
        return
    now = {d["map"]: d for d in map_digests(config)}
    for rec in recorded:
        cur = now.get(rec.get("map"))
        if cur is not None and cur["sha256"] != rec.get("sha256"):
            raise CheckpointError(
                f"{where}: map {rec['map']!r} was {rec.get('path')} (sha256 {str(rec.get('sha256'))[:12]}) "
                f"when the run was saved, but now resolves to {cur['path']} (sha256 {cur['sha256'][:12]}), "
                "a different file; load the run with the map file it was trained on")


def nonfinite_leaves(tree) -> list[str]:
    """Tree paths of the floating-point leaves of `tree` that hold a NaN or an infinity."""
    out = []
    for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
        a = np.asarray(x)
        if np.issubdtype(a.dtype, np.inexact) and not np.all(np.isfinite(a)):
            out.append(jax.tree_util.keystr(p))
    return out


def save(run_dir: str | Path, update: int, state, config: TrainConfig, host: dict | None = None,
         keep: int = 3) -> Path:
    """Write the checkpoint of `state` after `update` updates; keep the newest `keep`."""
    import orbax.checkpoint as ocp  # noqa: PLC0415

    root = checkpoint_dir(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{PREFIX}{update:09d}"
    if path.exists():
        shutil.rmtree(path)
    leaves = [np.asarray(x) for x in jax.tree.leaves(state)]
    ckpt = ocp.StandardCheckpointer()
    ckpt.save((path / STATE_DIR).absolute(), {f"{i:06d}": x for i, x in enumerate(leaves)})
    ckpt.wait_until_finished()
    meta = {"format": FORMAT, "update": int(update), "config": to_dict(config),
            "leaves": leaf_spec(state), "host": host or {}, "checksums": _checksums(path / STATE_DIR),
            "maps": map_digests(config)}
    tmp = path / (META_FILE + ".tmp")
    tmp.write_text(json.dumps(meta, indent=1, sort_keys=True))
    tmp.rename(path / META_FILE)
    for old in list_checkpoints(run_dir)[:-keep] if keep > 0 else []:
        shutil.rmtree(old)
    return path


def list_checkpoints(run_dir: str | Path, all_dirs: bool = False) -> list[Path]:
    """Finished checkpoints (with a meta.json), oldest first; `all_dirs`: every `update_<n>`
    directory, finished or not. Renamed `*.corrupt-<k>` directories are never listed."""
    root = checkpoint_dir(run_dir)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and _NAME.fullmatch(p.name)
                  and (all_dirs or (p / META_FILE).is_file()))


def latest(run_dir: str | Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def read_meta(path: str | Path) -> dict:
    path = Path(path)
    meta_path = path / META_FILE
    if not meta_path.is_file():
        raise CorruptCheckpointError(f"checkpoint {path}: no {META_FILE} (unfinished or not a checkpoint)")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CorruptCheckpointError(f"checkpoint {path}: {META_FILE} is corrupt ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: format {meta.get('format') if isinstance(meta, dict) else None!r}"
                              f" is not {FORMAT!r}")
    for key in ("update", "config", "leaves", "checksums", "host"):
        if key not in meta:
            raise CorruptCheckpointError(f"checkpoint {path}: {META_FILE} lacks {key!r}")
    return meta


def config_conflicts(saved: TrainConfig, current: TrainConfig) -> list[str]:
    """Fields (outside RESUME_FREE_FIELDS) on which the two configs differ, as 'name: a != b'."""
    a, b = to_dict(saved), to_dict(current)
    return [f"{k}: {a[k]!r} (checkpoint) != {b[k]!r} (now)" for k in a
            if k not in RESUME_FREE_FIELDS and a[k] != b[k]]


def restore(path: str | Path, template, config: TrainConfig) -> tuple[Any, dict]:
    """`(state, meta)` from checkpoint `path`; `template` is a state of the right structure
    (e.g. `trainer.init(key)`, or its `jax.eval_shape`). Raises CheckpointError on any mismatch."""
    import orbax.checkpoint as ocp  # noqa: PLC0415

    path = Path(path)
    meta = read_meta(path)
    try:
        saved_config = from_dict(meta["config"])
    except Exception as err:  # noqa: BLE001 - any malformed config is a refusal
        raise CheckpointError(f"checkpoint {path}: its config cannot be read ({err})") from None
    conflicts = config_conflicts(saved_config, config)
    if conflicts:
        raise CheckpointError(f"checkpoint {path} belongs to an incompatible run: " + "; ".join(conflicts))
    check_maps(f"checkpoint {path}", meta.get("maps"), config)
    spec = leaf_spec(template)
    if meta["leaves"] != spec:
        diff = [f"{s[0]} {s[1]} {s[2]} != {t[0]} {t[1]} {t[2]}"
                for s, t in zip(meta["leaves"], spec) if s != t][:5]
        if len(meta["leaves"]) != len(spec):
            diff.insert(0, f"{len(meta['leaves'])} leaves saved, {len(spec)} expected")
        raise CheckpointError(f"checkpoint {path}: state layout differs from this run's: " + "; ".join(diff))
    state_dir = path / STATE_DIR
    bad = corrupt_files(path, meta)
    if bad:
        raise CorruptCheckpointError(f"checkpoint {path}: corrupt or incomplete files: {', '.join(bad[:5])}")
    treedef = jax.tree.structure(template)
    leaves_t = jax.tree.leaves(template)
    abstract = {f"{i:06d}": jax.ShapeDtypeStruct(_shape(x), _dtype(x)) for i, x in enumerate(leaves_t)}
    try:
        restored = ocp.StandardCheckpointer().restore(state_dir.absolute(), abstract)
    except Exception as err:  # noqa: BLE001 - orbax raises many types for damaged data
        raise CorruptCheckpointError(f"checkpoint {path}: orbax could not read the state "
                                     f"({type(err).__name__}: {err})") from None
    leaves = []
    for i, t in enumerate(leaves_t):
        x = restored.get(f"{i:06d}")
        if x is None or tuple(x.shape) != _shape(t) or np.dtype(x.dtype) != _dtype(t):
            raise CorruptCheckpointError(f"checkpoint {path}: leaf {spec[i][0]} restored with the wrong shape/dtype")
        leaves.append(x)
    state = jax.tree.unflatten(treedef, leaves)
    bad = nonfinite_leaves(state)
    if bad:
        raise CheckpointError(f"checkpoint {path}: non-finite values (NaN or infinity) in leaf "
                              f"{bad[0]}{f' and {len(bad) - 1} more' if len(bad) > 1 else ''}; the run "
                              "diverged before it was saved")
    return state, meta


def _set_aside(path: Path) -> Path:
    """Rename a damaged checkpoint `update_<n>` to the first free `update_<n>.corrupt-<k>`."""
    k = 1
    while path.with_name(f"{path.name}.corrupt-{k}").exists():
        k += 1
    target = path.with_name(f"{path.name}.corrupt-{k}")
    path.rename(target)
    return target


def restore_latest(run_dir: str | Path, template, config: TrainConfig) -> tuple[Any, dict, list[str]]:
    """`(state, meta, notes)` from the newest intact checkpoint of `run_dir` (`--resume`).

    Newer checkpoints that are corrupt or incomplete are renamed `update_<n>.corrupt-<k>` (kept
    for inspection, never listed again) and each gets a note saying why; any other refusal (a
    checkpoint of another config, a non-finite state) is raised as it is, renaming nothing. With
    no intact checkpoint left, `CheckpointError` says so and what to do."""
    run_dir = Path(run_dir)
    notes: list[str] = []
    for path in reversed(list_checkpoints(run_dir, all_dirs=True)):
        try:
            state, meta = restore(path, template, config)
        except CorruptCheckpointError as err:
            moved = _set_aside(path)
            notes.append(f"resume: {err}; renamed it {moved.name}")
            continue
        if notes:
            notes.append(f"resume: resuming from the newest intact checkpoint, {path.name} "
                         f"(update {meta['update']})")
        return state, meta, notes
    root = checkpoint_dir(run_dir)
    why = f" ({len(notes)} damaged one(s) renamed *.corrupt-<k>)" if notes else ""
    raise CheckpointError(f"--resume: no intact checkpoint under {root}{why}; start the run again without "
                          f"--resume after removing {run_dir}, or give it another --exp-name")
