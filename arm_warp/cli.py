"""Command-line plumbing shared by ``scripts/``: one clear line and a non-zero exit for every bad argument."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys


class ArgumentParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors are one line on stderr (no usage dump) and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def positive_int(text: str) -> int:
    """An ``int`` of at least 1, for counts such as ``--num-envs``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """A ``float`` above 0, for durations such as ``--episode-length-s``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {value}")
    return value


def warp_device(text: str) -> str:
    """A Warp device name that exists on this machine (``cpu``, ``cuda:0``, …)."""
    import warp as wp

    quiet_warp()
    names = [d.alias for d in wp.get_devices()]
    if text == "cuda" and any(n.startswith("cuda") for n in names):
        return "cuda:0"
    if text not in names:
        raise argparse.ArgumentTypeError(f"device {text!r} is not available here; choose one of {', '.join(names)}")
    return text


def quiet_warp() -> None:
    """Keep Warp's start-up banner out of a script's output (call before Warp initialises)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING


def fail(prog: str, message: str, code: int = 1) -> None:
    """Print ``prog: message`` on stderr and exit with ``code``."""
    print(f"{prog}: {message}", file=sys.stderr)
    raise SystemExit(code)


def provenance(device) -> dict:
    """What a result file records of its making: the command line, the git commit, the date and the device (a Warp
    device or its name)."""
    import time

    import warp as wp

    device = wp.get_device(device)
    return {
        "command": "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]]),
        "git_commit": git_commit(),
        "date": time.strftime("%Y-%m-%d"),
        "device": str(device),
        "device_name": device.name,
    }


def write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place, so that a kill mid-write leaves the
    previous file, never a truncated one."""
    partial = f"{path}.partial"
    with open(partial, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(partial, path)


def write_json(path: str, data: dict) -> None:
    """``data`` as indented JSON, written as ``write_text`` does."""
    import json

    write_text(path, json.dumps(data, indent=2))


def write_result(path: str, data: dict, markdown: str) -> None:
    """A script's result: ``data`` as JSON at ``path`` (its folder made if need be) and ``markdown`` beside it, the
    same name ending in ``.md``, both written as ``write_text`` does; the Markdown printed."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_json(path, data)
    write_text(os.path.splitext(path)[0] + ".md", markdown)
    print(markdown, end="" if markdown.endswith("\n") else "\n")


def git_commit() -> str:
    """The commit of the code that runs: the value of ``ARM_WARP_COMMIT`` if set — a copy of the tree on another
    machine may carry a stale git repository, whose HEAD is not the code it holds — else the commit of the checkout
    this package runs from, with ``+dirty`` if tracked files have uncommitted changes (untracked files, such as the
    results a run is writing, do not count), else ``unknown``."""
    if os.environ.get("ARM_WARP_COMMIT"):
        return os.environ["ARM_WARP_COMMIT"]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        tracked = ["git", "status", "--porcelain", "--untracked-files=no"]
        status = subprocess.run(tracked, cwd=root, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")


# --- command lines from the config dataclasses ------------------------------------------------------------------------


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass (the house style puts one there), read from the class's source;
    an empty string for a field without one."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, [*body[1:], None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            value = after.value if isinstance(after, ast.Expr) else None
            text = value.value if isinstance(value, ast.Constant) and isinstance(value.value, str) else ""
            docs[node.target.id] = " ".join(text.split())
    return docs


def add_config_options(
    parser: argparse.ArgumentParser,
    cls,
    *,
    prefix: str = "",
    skip: tuple[str, ...] = (),
    choices: dict[str, tuple] | None = None,
    presets: dict[str, dict] | None = None,
    flatten: tuple[str, ...] = (),
) -> None:
    """One option per field of the frozen dataclass ``cls``: ``--field-name`` (``--parent.field-name`` for the
    fields of a nested dataclass), of the field's type, with its docstring and default as help. An option left out
    stays ``None`` in the parsed namespace, so ``config_from_options`` changes only what the command line sets.

    Args:
        parser: Where the options go.
        cls: A dataclass whose fields are ``int``, ``float``, ``str``, ``bool``, tuples of one of those, their
            ``| None`` forms, or nested dataclasses.
        prefix: Prepended to the option names (``"reward."``).
        skip: Fields that get no option.
        choices: Allowed values of some fields.
        presets: Fields set by name from a table (``{"variant": VARIANTS}``: ``--variant no_dpg``).
        flatten: Nested dataclass fields whose own fields take no prefix (``--batch-size``, not
            ``--algorithm.batch-size``).
    """
    import dataclasses
    import typing

    choices, presets = choices or {}, presets or {}
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    defaults = cls()
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        kind = hints[f.name]
        name = prefix + f.name
        if f.name not in presets and dataclasses.is_dataclass(kind):
            add_config_options(parser, kind, prefix=prefix if f.name in flatten else f"{name}.", choices=choices)
            continue
        default = getattr(defaults, f.name)
        option = "--" + name.replace("_", "-")
        kwargs = {"dest": name, "default": None}
        if f.name in presets:
            table = presets[f.name]
            kwargs["choices"] = tuple(table)
            default = next(k for k, v in table.items() if v == default)
        else:
            base = _base_type(kind)
            if base is bool:
                kwargs["action"] = argparse.BooleanOptionalAction
            elif typing.get_origin(base) is tuple:
                kwargs["type"], kwargs["nargs"] = typing.get_args(base)[0], "+"
            else:
                kwargs["type"] = base
            if f.name in choices:
                kwargs["choices"] = choices[f.name]
        shown = " ".join(str(v) for v in default) if isinstance(default, tuple) else default
        kwargs["help"] = f"{docs.get(f.name, '')} (default: {shown})".replace("``", "").strip()
        parser.add_argument(option, **kwargs)


def config_from_options(
    args: argparse.Namespace,
    config,
    *,
    prefix: str = "",
    presets: dict[str, dict] | None = None,
    flatten: tuple[str, ...] = (),
):
    """``config`` with the fields that ``args`` (parsed with ``add_config_options`` and the same ``prefix``,
    ``presets`` and ``flatten``) sets replaced."""
    import dataclasses

    presets = presets or {}
    changes = {}
    for f in dataclasses.fields(config):
        name = prefix + f.name
        value = getattr(config, f.name)
        if f.name not in presets and dataclasses.is_dataclass(value):
            nested = config_from_options(args, value, prefix=prefix if f.name in flatten else f"{name}.")
            if nested != value:
                changes[f.name] = nested
            continue
        given = getattr(args, name, None)
        if given is None:
            continue
        if f.name in presets:
            given = presets[f.name][given]
        elif isinstance(value, tuple):
            given = tuple(given)
        changes[f.name] = given
    return dataclasses.replace(config, **changes) if changes else config


def _base_type(kind):
    """``X`` of ``X | None``, else ``kind``."""
    import types
    import typing

    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        assert len(args) == 1, kind
        return args[0]
    return kind
