"""A wheel (``pip install .``, not an editable install) carries the shipped protocols and
profiles, and the installed exoapp finds them: ``exoapp run quick_demo`` works without the
checkout. Builds the wheel from a copy of the sources (pip fetches setuptools from the
package index, as any install does)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from exoapp import shipped

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted([*ROOT.glob("protocols/*.toml"), *ROOT.glob("profiles/*.toml"),
                  *ROOT.glob("profiles/*.py")])


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    for d in ("exoapp", "plugins", "profiles", "protocols"):
        shutil.copytree(ROOT / d, src / d, ignore=skip)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / f, src / f)
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                        str(out), str(src)], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = out.glob("exoapp-*.whl")
    return whl


def test_the_wheel_carries_every_shipped_protocol_and_profile(wheel):
    assert SHIPPED, "nothing shipped?"
    names = set(zipfile.ZipFile(wheel).namelist())
    data = [n for n in names if ".data/data/share/exoapp/" in n]
    want = {f"{f.parent.name}/{f.name}" for f in SHIPPED}
    got = {"/".join(n.split("/")[-2:]) for n in data}
    assert want <= got, sorted(want - got)
    assert not any(n.startswith(("profiles/", "protocols/")) for n in names)   # not packages


def _installed_exoapp() -> str | None:
    from importlib import metadata
    try:
        return metadata.distribution("exoapp").version
    except metadata.PackageNotFoundError:
        return None


def test_an_installed_wheel_finds_them_outside_any_checkout(wheel, tmp_path):
    before = _installed_exoapp()
    prefix = tmp_path / "prefix"
    # --ignore-installed: else pip uninstalls the exoapp this suite runs from (the
    # editable install of the venv) before installing into the prefix
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                        "--no-index", "--ignore-installed", "--prefix", str(prefix),
                        str(wheel)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    site = sysconfig.get_path("purelib", vars={"base": str(prefix),
                                                "platbase": str(prefix)})
    env = dict(os.environ, PYTHONPATH=site)   # this prefix's exoapp, the venv's numpy etc.
    work = tmp_path / "elsewhere"
    work.mkdir()
    code = ("import exoapp, exoapp.shipped as s; print(exoapp.__file__); "
            "print(s.shipped_dir('protocols')); print(s.shipped_dir('profiles'))")
    r = subprocess.run([sys.executable, "-c", code], cwd=work, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    pkg, protocols, profiles = (Path(x) for x in r.stdout.split("\n")[:3])
    assert pkg.is_relative_to(prefix.resolve()), pkg      # not the checkout's
    assert protocols == (prefix / "share/exoapp/protocols").resolve()
    assert profiles == (prefix / "share/exoapp/profiles").resolve()
    # the shipped demo by name, its profiles by name: checked as a run would load it
    r = subprocess.run([sys.executable, "-m", "exoapp", "protocol", "check", "quick_demo"],
                       cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "table4_set1" in r.stdout and "example_eccentric" in r.stdout
    # and the suite's own exoapp is still installed (its console script with it)
    assert _installed_exoapp() == before


def test_the_checkout_wins_over_an_installed_copy():
    # this test suite runs from the checkout (editable or not, the checkout is beside it)
    assert shipped.shipped_dir("protocols") == ROOT / "protocols"
    assert shipped.shipped_dir("profiles") == ROOT / "profiles"


def test_a_folder_of_that_name_beside_an_installed_exoapp_is_not_taken_for_a_checkout(
        monkeypatch, tmp_path):
    # site-packages/profiles/ may be some other distribution's package
    site, share = tmp_path / "site", tmp_path / "share/exoapp/profiles"
    (site / "profiles").mkdir(parents=True)
    share.mkdir(parents=True)
    monkeypatch.setattr(shipped, "_TOP", site)
    monkeypatch.setattr(shipped, "_installed", lambda name: share if name == "profiles"
                        else None)
    assert shipped.shipped_dir("profiles") == share
    assert shipped.shipped_dir("protocols") == site / "protocols"   # neither: named, missing
    (site / "pyproject.toml").write_text("")   # now it is a checkout
    assert shipped.shipped_dir("profiles") == site / "profiles"
