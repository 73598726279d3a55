"""The batch manifest (docs/scale.md): a TOML file listing prepare, train, export, play and eval items,
read into Items with their dependencies resolved and checked (unknown keys, missing inputs, cycles)."""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pdgs.errors import FormatError

MANIFEST_VERSION = 1
KINDS = ("prepare", "train", "export", "play", "eval")

# Per kind: the fields that name an input (another item's id, or a path relative to the manifest),
# which of them are required, and the optional plain-text fields. `args` (extra command-line
# arguments), `after` (extra dependencies), `resources` and `retries` are allowed on every item.
INPUTS = {
    "prepare": {"video": True, "audio": False, "transcript": False, "textgrid": False},
    "train": {"dataset": True},
    "export": {"run": True},
    "play": {"bundle": True, "audio": True, "transcript": False, "textgrid": False},
    "eval": {"target": True, "dataset": True},
}
# Which kind of item an input may name: a train item's dataset is a prepare item's output, etc.
INPUT_KINDS = {"dataset": ("prepare",), "run": ("train",), "bundle": ("export",), "target": ("export", "train")}
COMMON = {"id", "args", "after", "resources", "retries"}
RESOURCE_KEYS = {"num_cpus", "num_gpus", "memory"}
ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
DEFAULT_RETRIES = 3  # system failures (a worker or node lost); a command that fails is not retried


@dataclass(frozen=True)
class Item:
    """One piece of work: `inputs` maps a field to an item id (in `deps`) or an absolute path."""

    id: str
    kind: str
    inputs: dict[str, str]
    args: tuple[str, ...] = ()
    deps: tuple[str, ...] = ()
    resources: dict[str, float] = field(default_factory=dict)  # overrides the kind's defaults
    retries: int = DEFAULT_RETRIES


@dataclass(frozen=True)
class Manifest:
    path: Path
    items: dict[str, Item]  # in the manifest's order
    defaults: dict[str, dict[str, float]]  # [resources.KIND] tables

    def order(self) -> list[str]:
        """The ids, dependencies first, otherwise in the manifest's order."""
        done: list[str] = []
        seen: set[str] = set()

        def visit(i: str) -> None:
            if i not in seen:
                seen.add(i)
                for d in self.items[i].deps:
                    visit(d)
                done.append(i)

        for i in self.items:
            visit(i)
        return done

    def dependents(self, item_id: str) -> list[str]:
        """Every item that needs `item_id`, directly or through others."""
        out, todo = [], [item_id]
        while todo:
            cur = todo.pop()
            for i, it in self.items.items():
                if cur in it.deps and i not in out:
                    out.append(i)
                    todo.append(i)
        return out


def _check_resources(where: str, table) -> dict[str, float]:
    if not isinstance(table, dict):
        raise FormatError(f"{where}: resources must be a table such as {{num_cpus = 2, num_gpus = 1}}")
    unknown = sorted(set(table) - RESOURCE_KEYS)
    if unknown:
        raise FormatError(f"{where}: unknown resource {unknown[0]!r} (known: {', '.join(sorted(RESOURCE_KEYS))})")
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
            raise FormatError(f"{where}: resources.{k} must be a number >= 0, got {v!r}")
    return {k: float(v) for k, v in table.items()}


def _item(kind: str, n: int, raw) -> tuple[Item, dict[str, str]]:
    """-> the item with its inputs not yet resolved (raw strings), and those raw strings."""
    where = f"[[{kind}]] #{n + 1}"
    if not isinstance(raw, dict):
        raise FormatError(f"{where}: expected a table")
    item_id = raw.get("id")
    if not isinstance(item_id, str) or not ID_PATTERN.match(item_id):
        raise FormatError(f"{where}: needs an id of letters, digits, '.', '_' or '-' (up to 64), got {item_id!r}")
    where = f"{kind} item {item_id!r}"
    allowed = COMMON | set(INPUTS[kind])
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise FormatError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
    raw_inputs = {}
    for key, required in INPUTS[kind].items():
        value = raw.get(key)
        if value is None:
            if required:
                raise FormatError(f"{where}: missing {key!r}")
            continue
        if not isinstance(value, str) or not value:
            raise FormatError(f"{where}: {key!r} must be an item id or a path, got {value!r}")
        raw_inputs[key] = value
    args = raw.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise FormatError(f"{where}: args must be a list of strings")
    if any(a == "--out" or a.startswith("--out=") for a in args):
        raise FormatError(f"{where}: args must not set --out (pdgs-batch places every output under --out DIR)")
    after = raw.get("after", [])
    if not isinstance(after, list) or not all(isinstance(a, str) for a in after):
        raise FormatError(f"{where}: after must be a list of item ids")
    retries = raw.get("retries", DEFAULT_RETRIES)
    if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 100:
        raise FormatError(f"{where}: retries must be an integer from 0 to 100, got {retries!r}")
    resources = _check_resources(where, raw.get("resources", {}))
    item = Item(item_id, kind, {}, tuple(args), tuple(after), resources, retries)
    return item, raw_inputs


def load_manifest(path: str | Path) -> Manifest:
    """Read and check a manifest; every relative path is taken from the manifest's folder."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise FormatError(f"{path}: not a UTF-8 text file") from None
    version = doc.get("version")
    if version != MANIFEST_VERSION:
        raise FormatError(f"{path}: needs version = {MANIFEST_VERSION} (got {version!r})")
    unknown = sorted(set(doc) - {"version", "resources", *KINDS})
    if unknown:
        raise FormatError(f"{path}: unknown table {unknown[0]!r} (known: version, resources, {', '.join(KINDS)})")
    defaults = doc.get("resources", {})
    if not isinstance(defaults, dict) or sorted(set(defaults) - set(KINDS)):
        raise FormatError(f"{path}: [resources] may only hold tables named after the kinds ({', '.join(KINDS)})")
    defaults = {k: _check_resources(f"[resources.{k}]", v) for k, v in defaults.items()}
    base = path.resolve().parent
    pending: list[tuple[Item, dict[str, str]]] = []
    for kind in KINDS:
        entries = doc.get(kind, [])
        if not isinstance(entries, list):
            raise FormatError(f"{path}: {kind} must be an array of tables ([[{kind}]])")
        pending += [_item(kind, n, raw) for n, raw in enumerate(entries)]
    if not pending:
        raise FormatError(f"{path}: no items (add [[prepare]], [[train]], [[export]], [[play]] or [[eval]] tables)")
    kinds = {}
    for item, _ in pending:
        if item.id in kinds:
            raise FormatError(f"{path}: the id {item.id!r} is used twice")
        kinds[item.id] = item.kind
    items = {}
    for item, raw_inputs in pending:
        inputs, deps = {}, list(item.deps)
        for key, value in raw_inputs.items():
            if value in kinds:
                wanted = INPUT_KINDS.get(key)
                if wanted is None or kinds[value] not in wanted:
                    raise FormatError(f"{item.kind} item {item.id!r}: {key} = {value!r} names a {kinds[value]} item"
                                      + (f"; it takes a {' or '.join(wanted)} item or a path" if wanted else
                                         "; it takes a path"))
                inputs[key] = value
                deps.append(value)
            else:
                p = Path(value) if Path(value).is_absolute() else base / value
                if not p.exists():
                    raise FormatError(f"{item.kind} item {item.id!r}: {key} = {value!r} is neither an item id nor an "
                                      f"existing path ({p})")
                inputs[key] = str(p)
        for d in item.deps:
            if d not in kinds:
                raise FormatError(f"{item.kind} item {item.id!r}: after names no item: {d!r}")
        items[item.id] = Item(item.id, item.kind, inputs, item.args, tuple(dict.fromkeys(deps)), item.resources,
                              item.retries)
    manifest = Manifest(path, items, defaults)
    _check_acyclic(manifest)
    return manifest


def _check_acyclic(m: Manifest) -> None:
    state: dict[str, int] = {}  # 1: on the current path, 2: finished

    def visit(i: str, path: list[str]) -> None:
        if state.get(i) == 2:
            return
        if state.get(i) == 1:
            cycle = path[path.index(i):] + [i]
            raise FormatError(f"{m.path}: items depend on each other in a cycle: {' -> '.join(cycle)}")
        state[i] = 1
        for d in m.items[i].deps:
            visit(d, [*path, i])
        state[i] = 2

    for i in m.items:
        visit(i, [])
