"""lease/kernel_cache.py: a module compiled in one Warp cache loads from another without compiling,
after pack and unpack; bad parts are refused by name. CPU modules stand in for CUDA ones here (the
same binary + ``.meta`` pair, with ``.o`` for the binary)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path

import pytest

from lease import kernel_cache as kc
from warpfall import paths

KERNEL = textwrap.dedent(
    """
    import warp as wp
    wp.config.verbose = True

    @wp.kernel
    def add_one_kernel_cache_test(a: wp.array(dtype=float)):
        i = wp.tid()
        a[i] = a[i] + 1.0

    a = wp.zeros(3, dtype=float, device="cpu")
    wp.launch(add_one_kernel_cache_test, dim=3, inputs=[a], device="cpu")
    print("sum", a.numpy().sum())
    """
)


def run_kernel(script: Path, cache_root: Path) -> str:
    env = {**os.environ, "WARP_CACHE_PATH": str(cache_root)}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, check=True)
    return out.stdout + out.stderr


def version_dir(root: Path) -> Path:
    (d,) = [p for p in root.iterdir() if p.is_dir()]
    return d


def test_pack_unpack_loads_without_compiling(tmp_path):
    script = tmp_path / "kernel.py"
    script.write_text(KERNEL)
    first = run_kernel(script, tmp_path / "a")
    assert "(compiled)" in first and "sum 3.0" in first
    cache_a = version_dir(tmp_path / "a")
    files = kc.module_files(cache_a, binaries=(".o",))
    assert {f.suffix for f in files} == {".o", ".meta"}  # no .cpp source travels
    parts = kc.pack(cache_a, tmp_path / "out", part_mb=512 / 2**20, max_files=1000, binaries=(".o",))
    assert len(parts) > 1 and all(p.stat().st_size <= 512 for p in parts)  # cut into parts
    assert kc.parts_in(tmp_path / "out") == parts

    cache_b = tmp_path / "b" / cache_a.name  # Warp's <WARP_CACHE_PATH>/<version>
    assert kc.unpack(tmp_path / "out", cache_b) == len(files)
    second = run_kernel(script, tmp_path / "b")
    assert "(cached)" in second and "(compiled)" not in second and "sum 3.0" in second


def test_pack_refuses_too_many_parts_and_skips_an_empty_cache(tmp_path):
    module = tmp_path / "cache" / "wp_mod_abc"
    module.mkdir(parents=True)
    (module / "wp_mod_abc.sm90.cubin").write_bytes(os.urandom(4096))
    (module / "wp_mod_abc.meta").write_text("{}")
    (module / "wp_mod_abc.cu").write_text("// source")
    with pytest.raises(ValueError, match="more than --max-files 2"):
        kc.pack(tmp_path / "cache", tmp_path / "out", part_mb=1000 / 2**20, max_files=2)
    assert not (tmp_path / "out").exists()  # nothing written
    (parts,) = [kc.pack(tmp_path / "cache", tmp_path / "out", part_mb=15, max_files=8)]
    with tarfile.open(parts[0]) as tar:
        assert sorted(tar.getnames()) == ["wp_mod_abc/wp_mod_abc.meta", "wp_mod_abc/wp_mod_abc.sm90.cubin"]
    (tmp_path / "empty").mkdir()
    assert kc.pack(tmp_path / "empty", tmp_path / "out2", part_mb=15, max_files=8) == []


def test_unpack_refuses_missing_or_cut_parts(tmp_path):
    with pytest.raises(FileNotFoundError, match="holds no kcache.tgz.part"):
        kc.unpack(tmp_path, tmp_path / "cache")
    module = tmp_path / "cache" / "wp_m"
    module.mkdir(parents=True)
    (module / "wp_m.sm90.cubin").write_bytes(os.urandom(3000))
    (module / "wp_m.meta").write_text("{}")
    parts = kc.pack(tmp_path / "cache", tmp_path / "out", part_mb=1000 / 2**20, max_files=10)
    parts[1].unlink()
    with pytest.raises(ValueError, match="are not 0..*carry every part"):
        kc.unpack(tmp_path / "out", tmp_path / "new")
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "kcache.tgz.part0").write_bytes(parts[0].read_bytes())
    with pytest.raises(ValueError, match="not a whole kernel-cache archive"):
        kc.unpack(cut, tmp_path / "new")


def test_unpack_refuses_a_member_outside_the_cache(tmp_path):
    evil = tmp_path / "evil"
    evil.mkdir()
    payload = tmp_path / "x.meta"
    payload.write_text("{}")
    with tarfile.open(evil / "kcache.tgz.part0", "w:gz") as tar:
        tar.add(payload, arcname="../outside.meta")
    with pytest.raises(ValueError, match="not a file inside the cache"):
        kc.unpack(evil, tmp_path / "cache")
    assert not (tmp_path / "outside.meta").exists()


def test_main_names_bad_options(tmp_path, capsys):
    with pytest.raises(SystemExit):
        kc.main(["pack", str(tmp_path), "--part-mb", "0", "--cache", str(tmp_path)])
    assert "--part-mb 0.0" in capsys.readouterr().err
    assert kc.main(["unpack", str(tmp_path / "none"), "--cache", str(tmp_path / "c")]) == 2
    assert "holds no kcache.tgz.part" in capsys.readouterr().err


BUILD_SCRIPT = textwrap.dedent(
    """
    import json, sys
    from typing import Any
    import warp as wp

    @wp.kernel
    def scale_kernel_cache_build_test(a: wp.array(dtype=float), s: float):
        i = wp.tid()
        a[i] = a[i] * s

    @wp.kernel
    def double_kernel_cache_build_test(a: wp.array(dtype=Any)):  # generic: an overload per type
        i = wp.tid()
        a[i] = a[i] + a[i]

    a = wp.ones(8, dtype=float, device="cpu")
    wp.launch(scale_kernel_cache_build_test, dim=8, inputs=[a, 2.0], device="cpu")
    wp.launch(double_kernel_cache_build_test, dim=8, inputs=[a], device="cpu")
    wp.launch_tiled(scale_kernel_cache_build_test, dim=[1], inputs=[a, 2.0], block_dim=64, device="cpu")
    module = scale_kernel_cache_build_test.module
    ids = [module.get_module_identifier(block_dim=b) for b in (256, 64)]  # as a CUDA launch loads it
    json.dump({"ids": ids, "sum": float(a.numpy().sum())}, open(sys.argv[1], "w"))
    """
)


def run_build(tmp_path: Path, run: str) -> subprocess.CompletedProcess:
    """`python -m lease.kernel_cache build <tmp_path>/kc --run RUN`, from ``tmp_path``."""
    return subprocess.run(
        [sys.executable, "-m", "lease.kernel_cache", "build", str(tmp_path / "kc"), "--run", run],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(paths.ROOT)},
    )


def test_build_compiles_each_launched_module_as_a_cuda_launch_loads_it(tmp_path):
    """`build` runs a script on the CPU and packs, for each launched module, the CUBIN and PTX for
    sm_90 and the .meta under the names a CUDA device looks up: the default block size (256) for a
    plain launch, the given one for a tiled launch, each state of a module that grows."""
    script, info = tmp_path / "launches.py", tmp_path / "ids.json"
    script.write_text(BUILD_SCRIPT)
    out = run_build(tmp_path, f"{script} {info}")
    assert out.returncode == 0, out.stdout + out.stderr
    ran = json.loads(info.read_text())
    assert ran["sum"] == 7 * 4.0 + 8.0  # the script ran as usual (the tiled launch: one CPU thread)
    # three: the module as first launched, again once the generic kernel's overload joined it (its
    # hash changes, so a CUDA run loads it anew), and the tiled launch's block size
    assert "3 module variants compiled for sm_90, 0 left to the device" in out.stdout
    n = kc.unpack(tmp_path / "kc", tmp_path / "cache")
    for module_id in ran["ids"]:
        for name in (f"{module_id}.sm90.cubin", f"{module_id}.sm90.ptx", f"{module_id}.meta"):
            assert (tmp_path / "cache" / module_id / name).stat().st_size > 0, name
    assert n == 9
    assert (
        "double_kernel_cache_build_test"
        in (tmp_path / "cache" / ran["ids"][0] / f"{ran['ids'][0]}.meta").read_text()
    )


def test_build_refuses_a_missing_script_before_running_anything(tmp_path):
    out = run_build(tmp_path, "no_such_script.py --x")
    assert out.returncode == 2 and "no script 'no_such_script.py'" in out.stderr
    assert not (tmp_path / "kc").exists()
