"""Compile, on this CPU machine, the CUDA binaries of every Warp module a GPU training run loads, for the GPU's cache.

Why: a fresh GPU machine spends minutes of a 10-minute call compiling Warp's CUDA kernels (about two minutes in the
first training iteration alone on an H200). Warp's NVRTC is bundled in its wheel and compiles for any architecture
without a GPU (``wp.compile_aot_module(module, arch=90)``), so the compile can happen here, once per commit, and
travel as a tar of Warp's kernel cache: the GPU run then finds each module in the cache and only loads it.

How: in one process, on the CPU, this runs the device's own training call (``tools/device/run.sh train``: grasp,
seed 42, 5 s episodes, ``--cuda-graph --privileged-actor --updates-per-iteration 32``) at a tiny scale (4 worlds, 2
iterations), then a one-episode evaluation (the grid's ``evaluate.py``). Every time a Warp module is loaded on the
CPU, the state it is in at that moment (its live kernels, generic overloads included: a module whose kernel set
grows during the run is loaded, and compiled on the GPU, once per state) is compiled for sm_90 at the block size
a CUDA launch would use, into ``<out>/1.19.0/<module id>/`` — the layout ``Module.load`` looks up on a CUDA device:
``<id>.meta`` and ``<id>.sm90.cubin`` and/or ``<id>.sm90.ptx`` (a GPU whose driver is at least as new as Warp's CUDA
toolkit, 13.4 for Warp 1.19, loads PTX, an older one CUBIN; both are shipped by default). The block size is part of
the module's hash: a plain launch uses 256 on CUDA (1 on the CPU), a ``block_dim=N`` launch N, an occupancy query
(``wp.get_suggested_block_size``) the module's own default; a launch that asks for 1 on the CPU is Newton's
narrow phase, which asks for 128 on CUDA. One CUDA-only path is built by hand: at 1024 worlds Newton's narrow
phase splits GJK and MPR into four kernels (``add_split_narrow_phase``). The cache is then packed as
``<out>/kcache.tar.xz`` (split into parts under 60 MiB if larger) for ``tools/device/run.sh kcache``
(``tools/device/prepare.sh`` builds it beside ``../shared/device/pack.sh``'s chunks, which empty ``.device/``, and
moves it there after them). The CPU's own objects go to a separate cache
(``--cpu-cache``, kept between runs so that a second run skips the CPU compile).

What it cannot see (the GPU compiles these itself, and ``run.sh kcache`` run again after training names them): other
kernels that only CUDA code paths create or launch, and launches whose CUDA block size depends on the card or the
world count (``convert_newton_contacts_to_mjwarp_kernel``: 32 up to 256 contacts per multiprocessor, 256 above, as
at 1024 worlds). The versions must be the device's exactly (a module's hash covers its kernels' source): Warp 1.19.0,
Newton 1.8.0, MuJoCo Warp 3.17.0, and the arm_warp tree that travels (build again after any change to its kernels).

    python3 -m venv /tmp/aotvenv && . /tmp/aotvenv/bin/activate && pip install torch==2.13.0 \\
        && pip install -e . warp-lang==1.19.0
    OMP_NUM_THREADS=1 python tools/device/kernel_cache.py [--out .device/kcache] [--arch 90] [--format both]
    OMP_NUM_THREADS=1 python tools/device/kernel_cache.py --verify      # a fresh run that only looks the files up
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import os
import shutil
import sys
import tarfile
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [ROOT, os.path.join(ROOT, "scripts")]

from arm_warp.cli import ArgumentParser, fail, git_commit, positive_int  # noqa: E402

DEVICE_VERSIONS = {"warp-lang": "1.19.0", "newton": "1.8.0", "mujoco-warp": "3.17.0"}
"""What ``../shared/device/pack.sh`` installs on the GPU machine; a module's hash covers its kernels' source."""

CUDA_DEFAULT_BLOCK_DIM = 256
"""The block size of a CUDA launch that names none (``warp._src.context._resolve_launch_block_dim``)."""

CPU_FALLBACK_BLOCK_DIMS = (128,)
"""CUDA block sizes for a launch that asks for 1 on the CPU: Newton's ``NarrowPhase.block_dim`` (1 on the CPU, 128 on
CUDA) is the only such launch of a training run."""

PART_BYTES = 60 * 2**20
"""Largest part of the tar: a device call carries at most 64 MiB, the checkout included."""

TRAIN_ARGS = [
    "--task",
    "grasp",
    "--device",
    "cpu",
    "--seed",
    "42",
    "--max-iterations",
    "2",
    "--episode-length-s",
    "5",
    "--batch-size",
    "64",
    "--buffer-capacity",
    "4096",
    "--save-interval",
    "100000",
    "--cuda-graph",
    "--privileged-actor",
    "--updates-per-iteration",
    "32",
]
"""``run.sh train``'s flags, at a CPU's scale (the world count is ``--num-envs``)."""


@dataclass
class Variant:
    """One compiled (or looked-up) CUDA variant of a module: its state at one CPU load, at one block size."""

    module: str
    identifier: str
    block_dim: int
    files: list[str]
    seconds: dict[str, float] = field(default_factory=dict)
    """Compile time of each format (``cubin``, ``ptx``), codegen included."""
    error: str | None = None


@dataclass
class Recorder:
    """Hooks Warp's launches and module loads; at each CPU load compiles (or, with ``verify``, looks up) the CUDA
    variants of the module's current state under ``cache_root`` (Warp's versioned cache folder)."""

    cache_root: str
    arch: int
    formats: tuple[bool, ...]
    """``use_ptx`` values to compile: ``(False, True)`` for CUBIN and PTX."""
    verify: bool = False
    variants: dict[str, Variant] = field(default_factory=dict)
    """By module identifier (the module's name and the first 7 hex digits of its hash at that block size)."""
    _requested: threading.local = field(default_factory=threading.local)

    @contextlib.contextmanager
    def launching(self, block_dim: int | None) -> Iterator[None]:
        """Within a launch that asked for ``block_dim`` (``None``: none), before Warp resolves it for the CPU."""
        outer = getattr(self._requested, "value", ())
        self._requested.value = (*outer, block_dim)
        try:
            yield
        finally:
            self._requested.value = outer

    def cuda_block_dims(self, module: Any) -> tuple[int, ...]:
        """The block sizes a CUDA run would load ``module`` at, for the launch under way."""
        stack = getattr(self._requested, "value", ())
        if not stack:  # a load outside a launch (an occupancy query, wp.load_module): the module's default
            return (int(module.options["block_dim"]),)
        requested = stack[0]  # the outermost: launch_tiled's own, not the 1 it passes on to launch on the CPU
        if requested is None or requested <= 0:
            return (CUDA_DEFAULT_BLOCK_DIM,)
        return CPU_FALLBACK_BLOCK_DIMS if requested == 1 else (int(requested),)

    def loaded(self, module: Any, block_dims: tuple[int, ...]) -> None:
        """A module was loaded on the CPU: compile or look up its CUDA variants in the state it is in now."""
        for block_dim in block_dims:
            identifier = module.get_module_identifier(block_dim=block_dim)
            if identifier not in self.variants:
                self.variants[identifier] = (self._look_up if self.verify else self._compile)(module, block_dim)

    def _names(self, module: Any, block_dim: int) -> list[str]:
        names = [module._get_meta_name(block_dim=block_dim)]
        for use_ptx in self.formats:
            names.append(module._get_compile_output_name(None, self.arch, "", use_ptx=use_ptx, block_dim=block_dim))
        return names

    def _look_up(self, module: Any, block_dim: int) -> Variant:
        identifier = module.get_module_identifier(block_dim=block_dim)
        names = self._names(module, block_dim)
        missing = [n for n in names if not os.path.isfile(os.path.join(self.cache_root, identifier, n))]
        return Variant(module.name, identifier, block_dim, names, error=f"missing {missing}" if missing else None)

    def _compile(self, module: Any, block_dim: int) -> Variant:
        import warp as wp

        identifier = module.get_module_identifier(block_dim=block_dim)
        seconds, error = {}, None
        default = module.options["block_dim"]
        # compile_aot_module compiles the module's default variant; the hash of each block size is kept apart
        # (Module.hashers), so setting the default for the call compiles the variant a CUDA launch would load.
        module.options["block_dim"] = block_dim
        try:
            for use_ptx in self.formats:
                start = time.perf_counter()
                out = os.path.join(self.cache_root, identifier)
                paths = wp.compile_aot_module(module, arch=self.arch, module_dir=out, use_ptx=use_ptx)
                assert [os.path.dirname(p) for p in paths] == [out], (identifier, paths)
                seconds["ptx" if use_ptx else "cubin"] = round(time.perf_counter() - start, 2)
        except Exception as exc:  # one module's failure must not cost the others: reported, the GPU compiles it
            error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        finally:
            module.options["block_dim"] = default
        variant = Variant(module.name, identifier, block_dim, self._names(module, block_dim), seconds, error)
        times = ", ".join(f"{name} {t:.1f} s" for name, t in seconds.items())
        print(f"[kcache] {identifier} (block_dim {block_dim}): {times}{' ' + error if error else ''}", flush=True)
        return variant

    def install(self) -> None:
        """Wrap ``Module.load``, ``launch``, ``launch_tiled`` and ``get_suggested_block_size`` (Warp's own calls of
        ``launch`` inside ``warp._src.context`` included)."""
        import warp as wp
        import warp._src.context as context

        recorder = self
        load = context.Module.load

        def module_load(module: Any, device: Any, block_dim: int | None = None, *args: Any, **kwargs: Any) -> Any:
            loaded = load(module, device, block_dim, *args, **kwargs)
            if wp.get_device(device).is_cpu:
                recorder.loaded(module, recorder.cuda_block_dims(module))
            return loaded

        def wrap_launch(launch: Callable[..., Any]) -> Callable[..., Any]:
            def wrapped(*args: Any, **kwargs: Any) -> Any:
                block_dim = kwargs.get("block_dim")
                if isinstance(block_dim, context._ResolvedBlockDim):  # Warp's own replay: already resolved
                    block_dim = int(block_dim)
                with recorder.launching(block_dim):
                    return launch(*args, **kwargs)

            return wrapped

        suggested = context.get_suggested_block_size

        def get_suggested_block_size(kernel: Any, device: Any = None) -> tuple[int, int]:
            # On the CPU the answer is (1, 1) with no load; on CUDA it loads the module's default variant.
            if wp.get_device(device).is_cpu and not kernel.is_generic:
                recorder.loaded(kernel.module, (int(kernel.module.options["block_dim"]),))
            return suggested(kernel, device)

        context.Module.load = module_load
        for name, fn in (("launch", context.launch), ("launch_tiled", context.launch_tiled)):
            setattr(context, name, wrap_launch(fn))
            setattr(wp, name, getattr(context, name))
        context.get_suggested_block_size = wp.get_suggested_block_size = get_suggested_block_size


def add_split_narrow_phase(recorder: Recorder) -> Callable[[], None]:
    """Also compile the four kernels into which Newton's narrow phase splits GJK and MPR on CUDA only, above 8192
    generic convex pairs (4096 with its lean GJK-MPR; ``split_gjk_mpr`` in ``newton._src.sim.collide``): 1024 grasp
    worlds have ~54 000. Returns the call that builds them, after the run, as ``NarrowPhase.__init__`` of Newton
    1.8.0 builds them on CUDA, for each narrow phase the run built, and compiles them at the block sizes of their
    CUDA launches (``split_convex_block_dim``: 32 with accelerated support maps, else 128 as the narrow phase's
    ``block_dim`` on CUDA; the refinement's ``_REFINE_BLOCK_DIM``). The manifold kernel's ``writer_data`` is generic:
    its overload takes the type that the unsplit kernel was launched with."""
    import inspect

    from newton._src.geometry import narrow_phase as nph

    init = nph.NarrowPhase.__init__
    signature = inspect.signature(init)
    phases: list[tuple[Any, dict[str, Any]]] = []

    def narrow_phase_init(phase: Any, *args: Any, **kwargs: Any) -> None:
        init(phase, *args, **kwargs)
        given = signature.bind(phase, *args, **kwargs)
        given.apply_defaults()
        if not phase.split_gjk_mpr and phase.has_generic_convex_pairs:
            phases.append((phase, given.arguments))

    def build(phase: Any, arguments: dict[str, Any]) -> None:
        lean, accelerated = arguments["use_lean_gjk_mpr"], phase.convex_support_acceleration
        writer = arguments["contact_writer_warp_func"] or (
            nph._write_contact_simple_speculative if phase.speculative else nph.write_contact_simple
        )
        if lean:
            support = nph.support_map_lean_accelerated if accelerated else nph.support_map_lean
        else:
            support = nph.support_map_accelerated if accelerated else nph.support_map
        kernels = nph.create_narrow_phase_kernels_gjk_mpr_split(
            phase.external_aabb,
            writer if phase._group_reduction is None else nph.stage_contact_in_reducer,
            support_func=support,
            post_process_contact=nph.post_process_minkowski_only if lean else None,
            speculative=phase.speculative,
        )
        unsplit = phase.narrow_phase_kernel
        launched = next(iter(unsplit.overloads.values())) if unsplit.is_generic else unsplit
        split = 32 if accelerated else 128
        for kernel, block_dim in zip(kernels, (split, split, nph._REFINE_BLOCK_DIM, split), strict=True):
            if kernel.is_generic:  # the types of the unsplit kernel's launch, for the arguments of the same name
                declared = kernel.adj.arg_types
                kernel = kernel.add_overload(
                    [launched.adj.arg_types[n] if n == "writer_data" else t for n, t in declared.items()]
                )
            recorder.loaded(kernel.module, (block_dim,))  # (MPR, GJK, refinement, manifold)

    def build_all() -> None:
        for phase, arguments in phases:
            try:
                build(phase, arguments)
            except Exception as exc:  # the GPU then compiles them itself
                print(f"[kcache] the split narrow phase could not be built here: {type(exc).__name__}: {exc}")

    nph.NarrowPhase.__init__ = narrow_phase_init
    return build_all


def check_versions() -> None:
    """Fail unless the packages whose kernels are compiled are the device's versions."""
    for name, wanted in DEVICE_VERSIONS.items():
        try:
            have = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            have = "not installed"
        if have != wanted:
            fail(
                "kernel_cache.py",
                f"{name} is {have} here but {wanted} on the device: install {name}=={wanted} "
                "in this venv (see the docstring), or the GPU would miss every module",
            )


def run_training(num_envs: int, work: str) -> None:
    """The device's training call, then a one-episode evaluation of its checkpoint, on the CPU, in this process."""
    import evaluate
    import train

    log_dir = os.path.join(work, "run")
    started = time.perf_counter()
    rc = train.main([*TRAIN_ARGS, "--num-envs", str(num_envs), "--log-dir", log_dir])
    assert rc == 0, f"train.py exited with {rc}"
    summary = json.load(open(os.path.join(log_dir, "summary.json")))
    print(f"[kcache] training done in {time.perf_counter() - started:.0f} s", flush=True)
    rc = evaluate.main(
        [
            "--checkpoint",
            summary["checkpoint"],
            "--episodes",
            str(num_envs),
            "--sweep-episodes",
            "0",
            "--device",
            "cpu",
            "--out",
            os.path.join(work, "eval.json"),
        ]
    )
    assert rc == 0, f"evaluate.py exited with {rc}"


def pack(cache_base: str, version: str, out: str, manifest: dict) -> list[str]:
    """Write ``<out>/kcache.tar.xz`` (``<version>/<module id>/…`` and ``kcache.json``), split if above PART_BYTES."""
    for old in os.listdir(out):
        if old.startswith("kcache."):
            os.remove(os.path.join(out, old))
    with open(os.path.join(cache_base, "kcache.json"), "w") as f:
        json.dump(manifest, f, indent=1)
    tar_path = os.path.join(out, "kcache.tar.xz")
    with tarfile.open(tar_path, "w:xz") as tar:
        tar.add(os.path.join(cache_base, "kcache.json"), "kcache.json")
        tar.add(os.path.join(cache_base, version), version)
    if os.path.getsize(tar_path) <= PART_BYTES:
        return [tar_path]
    parts = []
    with open(tar_path, "rb") as whole:
        while chunk := whole.read(PART_BYTES):
            parts.append(f"{tar_path}.part{len(parts):02d}")
            with open(parts[-1], "wb") as f:
                f.write(chunk)
    os.remove(tar_path)
    return parts


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="kernel_cache.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(ROOT, ".device", "kcache"), help="default: .device/kcache")
    parser.add_argument("--arch", type=positive_int, default=90, help="CUDA architecture (90: H100 and H200)")
    parser.add_argument("--format", choices=("both", "cubin", "ptx"), default="both")
    parser.add_argument("--num-envs", type=positive_int, default=4, help="worlds of the CPU run (default 4)")
    parser.add_argument(
        "--cpu-cache",
        default=os.path.join(os.path.expanduser("~"), ".cache", "arm_warp-kcache-cpu"),
        help="Warp's cache for the CPU run's own objects (kept between runs)",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="unpack --out's tar and run again, looking each variant up, compiling none",
    )
    args = parser.parse_args(argv)
    check_versions()
    if not os.path.isdir(os.path.dirname(os.path.abspath(args.out))):
        fail(parser.prog, f"--out: the folder above {args.out} does not exist")

    import warp as wp

    version = wp.config.version
    formats = {"both": (False, True), "cubin": (False,), "ptx": (True,)}[args.format]
    work = tempfile.mkdtemp(prefix="kcache_")
    cache_base = os.path.join(work, "cache")
    if args.verify:
        names = os.listdir(args.out) if os.path.isdir(args.out) else []
        parts = sorted(p for p in names if p.startswith("kcache.tar.xz"))
        if not parts:
            fail(parser.prog, f"--verify: no kcache.tar.xz in {args.out}; build it first (without --verify)")
        joined = os.path.join(work, "kcache.tar.xz")
        with open(joined, "wb") as whole:
            for p in parts:
                with open(os.path.join(args.out, p), "rb") as part:
                    shutil.copyfileobj(part, whole)
        with tarfile.open(joined) as tar:
            tar.extractall(cache_base, filter="data")
        built = json.load(open(os.path.join(cache_base, "kcache.json")))
        formats = tuple(built["use_ptx"])
    os.makedirs(os.path.join(cache_base, version), exist_ok=True)
    wp.config.kernel_cache_dir = args.cpu_cache  # before Warp initialises (train.py's --device check does)
    recorder = Recorder(os.path.join(cache_base, version), args.arch, formats, verify=args.verify)
    recorder.install()
    build_split_narrow_phase = add_split_narrow_phase(recorder)
    started = time.perf_counter()
    run_training(args.num_envs, work)
    build_split_narrow_phase()
    seconds = time.perf_counter() - started
    variants = sorted(recorder.variants.values(), key=lambda v: v.identifier)
    failed = [v for v in variants if v.error]
    modules = {v.module for v in variants}
    if args.verify:
        print(
            f"[kcache] verify: {len(variants) - len(failed)} of {len(variants)} variants ({len(modules)} modules) "
            f"found under {args.out}'s tar in {seconds:.0f} s"
        )
        for v in failed:
            print(f"[kcache]   {v.identifier}: {v.error}")
        shutil.rmtree(work, ignore_errors=True)
        return 1 if failed else 0
    good = [v for v in variants if not v.error]
    for v in failed:  # (a folder with some of the files, dropped: the GPU compiles the module whole)
        shutil.rmtree(os.path.join(recorder.cache_root, v.identifier), ignore_errors=True)
    manifest = {
        "commit": git_commit(),
        "versions": {name: importlib.metadata.version(name) for name in DEVICE_VERSIONS},
        "arch": args.arch,
        "use_ptx": list(formats),
        "num_envs": args.num_envs,
        "modules": len({v.module for v in good}),
        "variants": [{"identifier": v.identifier, "block_dim": v.block_dim, "seconds": v.seconds} for v in good],
        "failed": [{"identifier": v.identifier, "block_dim": v.block_dim, "error": v.error} for v in failed],
    }
    os.makedirs(args.out, exist_ok=True)
    parts = pack(cache_base, version, args.out, manifest)
    size = sum(os.path.getsize(p) for p in parts)
    unpacked = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(recorder.cache_root) for f in fs)
    compile_s = {name: sum(v.seconds.get(name, 0.0) for v in variants) for name in ("cubin", "ptx")}
    shutil.rmtree(work, ignore_errors=True)
    print(
        f"[kcache] {len(good)} variants of {manifest['modules']} modules for sm_{args.arch} "
        f"({'+'.join('ptx' if p else 'cubin' for p in formats)}; {len(failed)} failed) in {seconds:.0f} s "
        f"(CUDA compile: {', '.join(f'{n} {t:.0f} s' for n, t in compile_s.items() if t)}); "
        f"{unpacked / 2**20:.1f} MiB unpacked, {size / 2**20:.1f} MiB packed: "
        f"{', '.join(os.path.relpath(p) for p in parts)}"
    )
    for v in failed:
        print(f"[kcache]   failed: {v.identifier} (block_dim {v.block_dim}): {v.error}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
