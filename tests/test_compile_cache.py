"""The persistent compilation cache, on by default for the fpic commands (issue 22)."""

import os
import pathlib
import shutil
import subprocess
import sys

import jax
import pytest

from fpic_jax.command_line import (
    compilation_cache_dir,
    enable_command_cache,
    enable_compilation_cache,
)


def test_cache_dir_follows_FPIC_CACHE_DIR(monkeypatch, tmp_path):
    monkeypatch.delenv("FPIC_CACHE_DIR")
    assert compilation_cache_dir() == pathlib.Path.home() / ".cache" / "fpic-jax" / "xla"
    monkeypatch.setenv("FPIC_CACHE_DIR", str(tmp_path / "c"))
    assert compilation_cache_dir() == tmp_path / "c"
    for off in ("off", "OFF", "0", "none"):
        monkeypatch.setenv("FPIC_CACHE_DIR", off)
        assert compilation_cache_dir() is None
    with pytest.raises(ValueError, match="FPIC_CACHE_DIR=off"):
        enable_compilation_cache()


def test_command_cache_on_by_default_off_on_request_user_choice_kept(monkeypatch, tmp_path):
    previous = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.setenv("FPIC_CACHE_DIR", "off")
        assert enable_command_cache() is None
        assert jax.config.jax_compilation_cache_dir is None
        monkeypatch.setenv("FPIC_CACHE_DIR", str(tmp_path / "c"))
        assert enable_command_cache() == str(tmp_path / "c")
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "c")
        assert (tmp_path / "c").is_dir()
        monkeypatch.setenv("FPIC_CACHE_DIR", str(tmp_path / "other"))  # a cache already set
        assert enable_command_cache() == str(tmp_path / "c")
        jax.config.update("jax_compilation_cache_dir", None)
        (tmp_path / "file").write_text("")
        monkeypatch.setenv("FPIC_CACHE_DIR", str(tmp_path / "file" / "c"))  # cannot be made
        with pytest.warns(RuntimeWarning, match="compilation cache off"):
            assert enable_command_cache() is None
    finally:
        jax.config.update("jax_compilation_cache_dir", previous)


@pytest.mark.slow
def test_fpic_command_fills_the_cache_by_default(tmp_path):
    """A cold ``fpic simulate`` writes its executables to ~/.cache/fpic-jax/xla by default, to
    FPIC_CACHE_DIR when set, and nowhere with FPIC_CACHE_DIR=off."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("JAX_COMPILATION_CACHE") and k != "FPIC_CACHE_DIR"}
    cmd = [sys.executable, "-m", "fpic_jax.cli", "simulate", "--plant", "dc-motor",
           "--set", "T=0.2"]
    default = tmp_path / "home" / ".cache" / "fpic-jax" / "xla"
    for value, folder in ((None, default), (str(tmp_path / "c"), tmp_path / "c"), ("off", None)):
        run_env = dict(env, HOME=str(tmp_path / "home"))
        if value is not None:
            run_env["FPIC_CACHE_DIR"] = value
        if folder is None:
            shutil.rmtree(tmp_path / "home")
        proc = subprocess.run(cmd, env=run_env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        if folder is not None:
            assert len(list(folder.iterdir())) > 0, value
        else:
            assert not (tmp_path / "home").exists()
