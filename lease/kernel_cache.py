"""Carry Warp's compiled kernels from one GPU lease to the next (docs/SPEED.md, "Kernel cache").

A fresh device machine compiles every Warp, Newton and MuJoCo Warp module on first use, about
three minutes of each lease. Warp loads a module without compiling when its cache directory holds
the module's binary and ``.meta`` file, so this script packs those two files of every module
(``pack``: gzip'd tar parts of at most ``--part-mb`` MiB, for ``$OUT``'s 16 MiB per file) and
puts them back on the next machine (``unpack``, from a carried folder) before anything compiles.
The cache is keyed by Warp itself (version directory, module hash, GPU architecture in the file
name), so a stale or foreign entry is never loaded: Warp compiles what does not match.

    python -m lease.kernel_cache pack "$OUT" [--max-files N]    # on the device, after a stage
    python -m lease.kernel_cache unpack .kcache                  # on the device, before one
    python -m lease.kernel_cache build .kcache [--run "SCRIPT ARGS" ...]  # here, without a GPU

``build`` makes the cache without a GPU: it runs the given scripts on Warp's CPU device, and at
every kernel launch compiles the launched module as the GPU would load it at that moment (its
kernels so far, the block size a CUDA launch resolves) to sm_``--arch`` CUBIN and PTX with Warp's
bundled NVRTC, then packs those. Modules only a CUDA run reaches still compile on the device.
"""

from __future__ import annotations

import argparse
import inspect
import io
import os
import runpy
import shlex
import sys
import tarfile
import tempfile
from pathlib import Path

from lease.kcache import PART_PREFIX, parts_in
from warpfall.io import atomic_write_bytes

CUDA_BINARIES = (".cubin", ".ptx")


def cache_dir() -> Path:
    """Warp's kernel cache directory for this process (``WARP_CACHE_PATH`` or Warp's default)."""
    import warp as wp

    wp.init()
    return Path(wp.config.kernel_cache_dir)


def module_files(cache: Path, binaries: tuple[str, ...] = CUDA_BINARIES) -> list[Path]:
    """The binary and ``.meta`` files of every module in ``cache`` that has a binary ending in one
    of ``binaries``, relative to ``cache``, sorted (sources and objects of other kinds are left)."""
    out = []
    for module in sorted(p for p in cache.iterdir() if p.is_dir()):
        bins = sorted(f for f in module.iterdir() if f.is_file() and f.name.endswith(binaries))
        metas = sorted(module.glob("*.meta"))
        if bins and metas:
            out += [f.relative_to(cache) for f in (*bins, *metas)]
    return out


def pack(cache: Path, out: Path, part_mb: float, max_files: int, binaries=CUDA_BINARIES) -> list[Path]:
    """Write ``cache``'s module files as ``out/kcache.tgz.part<i>`` (each at most ``part_mb`` MiB);
    returns the parts, ``[]`` when there is nothing to pack.

    Raises:
        ValueError: more than ``max_files`` parts would be needed (nothing is written).
    """
    files = module_files(cache, binaries)
    if not files:
        return []
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=6) as tar:
        for rel in files:
            tar.add(cache / rel, arcname=rel.as_posix())
    data, size = buf.getvalue(), max(1, int(part_mb * 2**20))
    chunks = [data[i : i + size] for i in range(0, len(data), size)]
    if len(chunks) > max_files:
        raise ValueError(
            f"the kernel cache packs to {len(data) / 2**20:.1f} MiB, {len(chunks)} parts of "
            f"{part_mb} MiB, more than --max-files {max_files}: pass a larger --part-mb or "
            "--max-files, or pack in a call that returns fewer files"
        )
    return [atomic_write_bytes(out / f"{PART_PREFIX}{i}", chunk) for i, chunk in enumerate(chunks)]


def unpack(folder: Path, cache: Path) -> int:
    """Put the modules packed in ``folder``'s parts into ``cache``; returns the number of files.

    Raises:
        FileNotFoundError: ``folder`` has no parts.
        ValueError: the parts are not one whole archive (a part missing or cut), or a member would
            land outside ``cache``.
    """
    parts = parts_in(folder)
    if not parts:
        raise FileNotFoundError(f"{folder} holds no {PART_PREFIX}<i> files (made by `pack`)")
    numbers = [int(p.name[len(PART_PREFIX) :]) for p in parts]
    if numbers != list(range(len(parts))):
        raise ValueError(f"{folder}: parts {numbers} are not 0..{len(parts) - 1}: carry every part")
    data = b"".join(p.read_bytes() for p in parts)
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
            members = tar.getmembers()
            for m in members:
                target = (cache / m.name).resolve()
                if not m.isfile() or cache.resolve() not in target.parents:
                    raise ValueError(f"{folder}: member {m.name!r} is not a file inside the cache")
            cache.mkdir(parents=True, exist_ok=True)
            tar.extractall(cache, members=members, filter="data")
    except (tarfile.TarError, EOFError, OSError) as e:
        raise ValueError(f"{folder}: the parts are not a whole kernel-cache archive ({e})") from None
    return len(members)


def study_runs(scratch: Path) -> list[str]:
    """What the study's device calls launch (``gpu_train.sh``'s training of the baselines and its
    evaluation), at the smallest size that reaches every kernel; outputs go under ``scratch``."""
    return [
        f"train.py --baselines --iterations 1 --num-envs 8 --device cpu --run-dir {scratch}/runs "
        f"--policy-out {scratch}/policies --clustering results/clusters.json",
        f"evaluate.py --all-poses --poses 0 --episodes 1 --device cpu --out {scratch}/eval --no-progress",
    ]


CUDA_DEFAULT_BLOCK_DIM = 256  # what a CUDA launch resolves an omitted block_dim to (Warp 1.19)


class LaunchCompiler:
    """Wrap ``wp.launch`` so that each launched module is compiled for CUDA ``arch`` as it stands.

    A module's hash covers the kernels it holds when loaded, and MuJoCo Warp adds kernels to
    modules as a run goes on, so compiling after the run would miss the earlier variants: this
    compiles at the launch, before the module can change. Returns nothing; ``compiled`` counts.
    """

    def __init__(self, arch: int):
        import warp as wp
        import warp._src.context as ctx

        self.arch, self.wp, self.ctx = arch, wp, ctx
        self.original, self.original_tiled = ctx.launch, ctx.launch_tiled
        self.tiled_block_dim = None  # launch_tiled's block size, which it resolves for the CPU to 1
        self.signature = inspect.signature(self.original)
        self.seen: set[tuple[str, bytes, int]] = set()
        self.compiled, self.failed = 0, []

    def __enter__(self):
        self.wp.launch = self.ctx.launch = self.launch
        self.wp.launch_tiled = self.ctx.launch_tiled = self.launch_tiled
        return self

    def __exit__(self, *exc):
        self.wp.launch = self.ctx.launch = self.original
        self.wp.launch_tiled = self.ctx.launch_tiled = self.original_tiled

    def launch_tiled(self, *args, **kwargs):
        self.tiled_block_dim = kwargs.get("block_dim")
        try:
            return self.original_tiled(*args, **kwargs)
        finally:
            self.tiled_block_dim = None

    def launch(self, *args, **kwargs):
        bound = self.signature.bind(*args, **kwargs).arguments
        kernel, block_dim = bound["kernel"], bound.get("block_dim")
        if self.tiled_block_dim is not None:
            block_dim = self.tiled_block_dim
        cuda_block_dim = block_dim if block_dim is not None and block_dim > 0 else CUDA_DEFAULT_BLOCK_DIM
        if kernel.is_generic:  # the overload the launch will add, so that the hash includes it
            kernel = kernel._add_normalized_overload(
                kernel.infer_argument_types([*bound.get("inputs", []), *bound.get("outputs", [])])
            )
        self.compile(kernel.module, cuda_block_dim)
        return self.original(*args, **kwargs)

    def compile(self, module, block_dim: int) -> None:
        key = (module.name, module.get_module_hash(block_dim), block_dim)
        if key in self.seen:
            return
        self.seen.add(key)
        saved = module.options["block_dim"]
        module.options["block_dim"] = block_dim
        try:
            for use_ptx in (False, True):  # the device picks CUBIN or PTX by its driver's version
                self.wp.compile_aot_module(module, arch=self.arch, use_ptx=use_ptx)
            self.compiled += 1
        except Exception as e:  # e.g. libmathdx's LTO kernels, which need a GPU: left to the device
            self.failed.append(f"{module.name}: {str(e).splitlines()[0]}")
        finally:
            module.options["block_dim"] = saved


def build(runs: list[str], out: Path, arch: int, part_mb: float, max_files: int) -> list[Path]:
    """Run each of ``runs`` (``"script.py arg ..."``, in this process, on the CPU) under a
    ``LaunchCompiler`` into a fresh kernel cache, then ``pack`` its CUDA modules into ``out``."""
    for run in runs:
        script = shlex.split(run)[0]
        if not Path(script).is_file():
            raise FileNotFoundError(f"--run {run!r}: no script {script!r} (give a path to a .py file)")
    cache = Path(tempfile.mkdtemp(prefix="kcache_build_"))
    os.environ["WARP_CACHE_PATH"] = str(cache)
    import warp as wp

    wp.init()
    with LaunchCompiler(arch) as compiler:
        for run in runs:
            argv = shlex.split(run)
            saved_argv, sys.argv = sys.argv, argv
            try:
                runpy.run_path(argv[0], run_name="__main__")
            except SystemExit as e:
                if e.code not in (None, 0):
                    raise RuntimeError(f"--run {run!r} exited with {e.code}") from None
            finally:
                sys.argv = saved_argv
    print(
        f"kernel cache: {compiler.compiled} module variants compiled for sm_{arch}, "
        f"{len(compiler.failed)} left to the device:",
        *compiler.failed,
        sep="\n  ",
    )
    return pack(Path(wp.config.kernel_cache_dir), out, part_mb, max_files)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("pack", help="pack the CUDA kernel cache into OUT")
    p.add_argument("out", type=Path)
    u = sub.add_parser("unpack", help="put a packed cache back (before any kernel compiles)")
    u.add_argument("folder", type=Path)
    b = sub.add_parser("build", help="compile, without a GPU, what the given runs launch; pack it into OUT")
    b.add_argument("out", type=Path)
    b.add_argument(
        "--run",
        action="append",
        metavar='"SCRIPT ARGS"',
        help="a script and its arguments, run on the CPU (repeat for several; default: the study's "
        "baselines training and evaluation, study_runs())",
    )
    b.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100 and H200)")
    for q in (p, b):
        q.add_argument("--part-mb", type=float, default=15.0, help="MiB per part (16 a file come back)")
        q.add_argument("--max-files", type=int, default=8, help="at most this many parts")
    for q in (p, u):
        q.add_argument("--cache", type=Path, default=None, help="the kernel cache (default: Warp's)")
    args = ap.parse_args(argv)
    if args.verb in ("pack", "build") and (args.part_mb <= 0 or args.max_files < 1):
        ap.error(f"--part-mb {args.part_mb} and --max-files {args.max_files} must be positive")
    if args.verb == "build":
        try:
            runs = args.run or study_runs(Path(tempfile.mkdtemp(prefix="kcache_runs_")))
            parts = build(runs, args.out, args.arch, args.part_mb, args.max_files)
        except (ValueError, FileNotFoundError, RuntimeError) as e:
            print(f"kernel_cache.py: {e}", file=sys.stderr)
            return 2
        total = sum(p.stat().st_size for p in parts)
        print(f"kernel cache: {len(parts)} parts, {total / 2**20:.1f} MiB in {args.out}")
        return 0
    cache = args.cache or cache_dir()
    try:
        if args.verb == "pack":
            parts = pack(cache, args.out, args.part_mb, args.max_files)
            total = sum(p.stat().st_size for p in parts)
            print(f"kernel cache: {len(parts)} parts, {total / 2**20:.1f} MiB from {cache} in {args.out}")
        else:
            n = unpack(args.folder, cache)
            print(f"kernel cache: {n} files from {args.folder} into {cache}")
    except (ValueError, FileNotFoundError) as e:
        print(f"kernel_cache.py: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
