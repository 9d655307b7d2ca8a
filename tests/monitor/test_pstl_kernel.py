"""Building the C kernel: cached by content, and a clear error without a compiler."""

from __future__ import annotations

import pytest

from pomsrl.monitor import kernel
from pomsrl.monitor.errors import KernelError


def test_build_compiles_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("POMSRL_CACHE", str(tmp_path))
    first = kernel.build()
    assert first.parent == tmp_path and first.stat().st_size > 0
    stamp = first.stat().st_mtime_ns
    assert kernel.build() == first and first.stat().st_mtime_ns == stamp  # reused, not rebuilt
    assert [p.name for p in tmp_path.iterdir()] == [first.name]  # no temporary left behind


def test_missing_compiler_is_a_kernel_error(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty folder: no cc, gcc or clang
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("POMSRL_CACHE", str(tmp_path / "cache"))
    with pytest.raises(KernelError, match="no C compiler found"):
        kernel.build()
