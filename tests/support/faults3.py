"""Build Faults3.fmu, the FMI 3.0 test FMU of the master's error paths (Faults3.c).

Faults3.c (tests/data/fmi3) is a one-integrator model on the project's own FMI 3.0 glue
(fmu/glue), whose fmi3DoStep it wraps to inject faults.  The glue's object is
compiled on its own and its fmi3DoStep renamed to glue_fmi3DoStep (objcopy), so
the wrapper is the FMU's fmi3DoStep; the glue's md_gen writes the model
description from Faults3.c's variable table.

Usage: ``python tests/support/faults3.py OUT_DIR``
"""
import hashlib
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).parent
GLUE = HERE.parents[1] / "fmu" / "glue"


def _run(command):
    done = subprocess.run([str(c) for c in command], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, command))} failed:\n{done.stderr}")


def build(folder, compiler):
    """Compile and zip Faults3.fmu in ``folder``; return its path.

    Parameters
    ----------
    folder : Path
        Where the FMU is written.
    compiler : str
        A C99 compiler taking gcc's options (cc, gcc).

    Raises
    ------
    RuntimeError
        If a compiler or objcopy call fails; the message holds its output.
    """
    objcopy = shutil.which("objcopy")
    if objcopy is None:
        raise RuntimeError("building Faults3.fmu needs objcopy (binutils) on PATH")
    source = HERE.parent / "data" / "fmi3" / "Faults3.c"
    token = "{%s}" % hashlib.md5(source.read_bytes()).hexdigest()
    with tempfile.TemporaryDirectory(prefix="faults3-") as tmp:
        tmp = Path(tmp)
        (tmp / "config.h").write_text((HERE.parents[1] / "fmu" / "config.h.in").read_text()
                                      .replace("@MODEL@", "Faults3").replace("@MODEL_GUID@", token))
        flags = ["-std=c99", "-O2", "-fPIC", f"-I{tmp}", f"-I{GLUE}",
                 f"-I{Path(fmpy.__file__).parent / 'c-code'}"]
        glue = tmp / "fmi3_glue.o"
        _run([compiler, *flags, "-c", GLUE / "fmi3_glue.c", "-o", glue])
        _run([objcopy, "--redefine-sym", "fmi3DoStep=glue_fmi3DoStep", glue])
        sources = [glue, GLUE / "instance.c", GLUE / "rk4.c", source]
        library = tmp / "binaries" / fmpy.platform_tuple / "Faults3.so"  # FMI 3.0 layout
        library.parent.mkdir(parents=True)
        _run([compiler, *flags, "-shared", *sources, "-o", library, "-lm"])
        md_gen = tmp / "md_gen"
        _run([compiler, *flags, "-DFMI_VERSION=3", GLUE / "md_gen.c", *sources, "-o", md_gen,
              "-lm"])
        _run([md_gen, tmp / "modelDescription.xml", tmp / "buildDescription.xml", "Faults3.c"])
        fmu = Path(folder) / "Faults3.fmu"
        with zipfile.ZipFile(fmu, "w") as z:
            z.write(tmp / "modelDescription.xml", "modelDescription.xml")
            z.write(library, library.relative_to(tmp).as_posix())
    return fmu


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python tests/support/faults3.py OUT_DIR")
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print(build(out, shutil.which("cc") or "gcc"))
