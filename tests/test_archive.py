"""Foreign FMUs: ``fracimp_fmu.archive.extract_fmu`` refuses archives that are unsafe to unpack, naming the
member; ``fracimp check`` reports them as failed findings (``static.archive``, FMI 2.0.4 §2.3) and
``fracimp run`` refuses them in one line. The archives are crafted here, small on disk: each carries a
good FMU (tests/cfmu) plus one bad member.
"""

import json
import os
import shutil
import stat
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import pytest

from cfmu.build import build_c_fmu
from fracimp_fmu.archive import ArchiveError, extract_fmu

FRACIMP = shutil.which("fracimp", path=str(Path(sys.executable).parent)) or "fracimp"


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return build_c_fmu(tmp_path_factory.mktemp("archive"))


def _with(good, path, add):
    """A copy of the good FMU at ``path`` with ``add(zipfile)`` writing the bad members."""
    shutil.copy(good, path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns on a duplicate name: that is the point
        with zipfile.ZipFile(path, "a", zipfile.ZIP_DEFLATED) as z:
            add(z)
    return path


def _symlink(z, name, target):
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    z.writestr(info, target)


def _bomb(z):
    with z.open("resources/zeros.bin", "w") as f:  # 8 MiB of zeros, about 8 KB packed
        for _ in range(8):
            f.write(bytes(1 << 20))


CASES = {
    "absolute": (lambda z: z.writestr("/tmp/fracimp-absolute-member", "x"), "/tmp/fracimp-absolute-member",
                 "absolute path"),
    "zip-slip": (lambda z: z.writestr("resources/../../fracimp-slipped", "x"), "resources/../../fracimp-slipped",
                 "zip slip"),
    "symlink": (lambda z: (_symlink(z, "resources/link", "/tmp"), z.writestr("resources/link/fracimp-through", "x")),
                "resources/link", "symbolic link"),
    "duplicate": (lambda z: z.writestr("modelDescription.xml", "<fmiModelDescription/>"), "modelDescription.xml",
                  "appears twice"),
    "bomb": (_bomb, "resources/zeros.bin", "zip bomb"),
}


@pytest.mark.parametrize("kind", CASES)
def test_unsafe_archive_is_refused_naming_the_member(good, tmp_path, kind):
    add, member, words = CASES[kind]
    bad = _with(good, tmp_path / f"{kind}.fmu", add)
    dest = tmp_path / "dest" / "inner"
    with pytest.raises(ArchiveError) as e:
        extract_fmu(bad, dest)
    assert e.value.member == member and repr(member) in str(e.value) and words in str(e.value)
    assert bad.name in str(e.value) and len(str(e.value).splitlines()) == 1
    assert not (tmp_path / "fracimp-slipped").exists() and not Path("/tmp/fracimp-through").exists()
    assert not Path("/tmp/fracimp-absolute-member").exists()
    assert not any(dest.rglob("*")) if dest.exists() else True  # nothing unpacked from a refused archive


def test_a_good_fmu_unpacks_whole_and_limits_are_checked(good, tmp_path):
    folder = extract_fmu(good)
    try:
        with zipfile.ZipFile(good) as z:
            for info in z.infolist():
                assert (folder / info.filename).read_bytes() == z.read(info)
    finally:
        shutil.rmtree(folder)
    with pytest.raises(ArchiveError, match="more than max_member_bytes = 100"):
        extract_fmu(good, tmp_path / "small", max_member_bytes=100)
    with pytest.raises(ArchiveError, match="3 members, more than max_members = 2"):
        extract_fmu(good, tmp_path / "few", max_members=2)
    with pytest.raises(ValueError, match="max_ratio = 0 must be > 0"):
        extract_fmu(good, tmp_path / "r", max_ratio=0)
    (tmp_path / "junk.fmu").write_bytes(b"not a zip")
    with pytest.raises(ArchiveError, match="not a readable zip archive"):
        extract_fmu(tmp_path / "junk.fmu")


def test_check_fails_unsafe_archives_with_a_finding_not_a_traceback(good, tmp_path):
    paths = [_with(good, tmp_path / f"{kind}.fmu", CASES[kind][0]) for kind in CASES]
    proc = subprocess.run([FRACIMP, "check", *map(str, paths), "--no-progress", "--json", str(tmp_path / "r.json")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    reports = {Path(r["path"]).stem: r for r in json.loads((tmp_path / "r.json").read_text())["fmus"]}
    for kind, (_, member, words) in CASES.items():
        [f] = [f for f in reports[kind]["findings"] if f["outcome"] == "fail"]
        assert f["rule"] == "static.archive" and f["subject"] == member and words in f["message"], f
        assert f["section"] == "FMI 2.0.4 §2.3, FMI 3.0 §2.5"  # the version is not read from an unsafe archive
        assert not [g for g in reports[kind]["findings"] if g["rule"].startswith("dynamic")]  # nothing was run
    assert not (tmp_path.parent / "fracimp-slipped").exists()


def test_check_refuses_a_huge_model_description_before_parsing_it(good, tmp_path):
    """The limit is --max-model-description (MiB); a 2 MiB modelDescription against a 1 MiB limit."""
    fmu = tmp_path / "Huge.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":  # incompressible padding: no zip bomb, just large
                data = data.replace(b"<ModelVariables>", b"<!-- " + os.urandom(1 << 20).hex().encode()
                                    + b" --><ModelVariables>")
            z.writestr(info.filename, data)
    proc = subprocess.run([FRACIMP, "check", str(fmu), "--no-progress", "--max-model-description", "1",
                           "--json", str(tmp_path / "r.json")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stdout + proc.stderr
    [f] = json.loads((tmp_path / "r.json").read_text())["fmus"][0]["findings"]
    assert (f["rule"], f["outcome"]) == ("static.model-description", "fail")
    assert "more than the limit of 1048576" in f["message"] and "--max-model-description" in f["message"]


def test_run_refuses_an_unsafe_fmu_in_one_line(good, tmp_path):
    bad = _with(good, tmp_path / "Slip.fmu", CASES["zip-slip"][0])
    system = tmp_path / "system.toml"
    system.write_text(f'[experiment]\nstart_time = 0.0\nstop_time = 0.01\n\n[instances.a]\nfmu = "{bad}"\n'
                      f'step = 1e-3\n')
    proc = subprocess.run([FRACIMP, "run", str(system), "--no-progress"], capture_output=True, text=True,
                          timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "Slip.fmu" in lines[0] and "resources/../../fracimp-slipped" in lines[0] and "zip slip" in lines[0]
    assert not (tmp_path.parent / "fracimp-slipped").exists()


def test_the_master_refuses_an_unsafe_or_huge_fmu_before_fmpy_parses_it(good, tmp_path):
    """``fracimp run`` reads descriptions through check_archive first (central directory only)."""
    from fracimp_fmu.archive import ArchiveError, check_archive
    from fracimp_fmu.cosim import System
    from fracimp_fmu.cosim.validate import read_descriptions

    check_archive(good)  # the good one passes with the default limit
    with pytest.raises(ArchiveError, match=r"CLinear.fmu: modelDescription.xml is \d+ bytes, more than the limit of 1024"):
        check_archive(good, max_model_description=1024)  # its XML is a few kB
    system = System(stop_time=0.01)
    system.add("a", _with(good, tmp_path / "Slip.fmu", CASES["zip-slip"][0]), step=1e-3)
    descriptions, problems = read_descriptions(system)
    assert descriptions == {} and len(problems) == 1 and "zip slip" in problems[0] and "'a'" in problems[0]
