"""Build the C test FMU ``CLinear.fmu`` with the machine's gcc (a third-party-style FMU, not pythonfmu)."""

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).parent
GUID = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"


def build_c_fmu(out_dir, guid=GUID, name="CLinear.fmu"):
    """Compile ``clinear.c`` and zip it with its modelDescription; ``guid`` other than :data:`GUID`
    writes that GUID into the XML while the binary keeps the right one (a broken FMU for checkers)."""
    if shutil.which("gcc") is None:
        raise RuntimeError("gcc is needed to build the C test FMU")
    out_dir = Path(out_dir)
    work = out_dir / (name + ".build")
    lib = work / "binaries" / "linux64" / "CLinear.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", f"-I{headers}",
                    str(HERE / "clinear.c"), "-o", str(lib), "-lm"], check=True)
    xml = (HERE / "modelDescription.xml").read_text().replace(GUID, guid)
    fmu = out_dir / name
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, "binaries/linux64/CLinear.so")
        z.write(HERE / "clinear.c", "sources/clinear.c")
    return fmu
