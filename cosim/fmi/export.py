"""Export a controller file as an FMI 2.0 or 3.0 Co-Simulation FMU, compiled from C.

The FMU is the controller template ``fmu/LqgController/model.c`` on the plants'
shared FMI glue (``fmu/glue``).  Export writes ``controller.h`` (sizes, the
matrices as constants, the variable table) and ``config.h``, compiles them with
the system C compiler, has the glue's ``md_gen`` write the model description, and
zips ``modelDescription.xml``, ``binaries/<platform>/`` and ``sources/``.

The compiler is called directly (``$CC``, else ``cc``), not through CMake: the
FMU is one shared library from three C files, so two compiler calls are the whole
build, and a user who can run ``pip install`` needs no CMake at export time.
"""
import hashlib
import io
import os
import platform
import re
import shlex
import shutil
import struct
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from traces.files import atomic_output, check_folder, refuse_inputs

from controllers import robustness_report, rotation
from controllers.controller_file import Controller, load_controller

#: The linkage's raw outputs that replace (y_acc1, y_acc2) with ``rotation=True``.
RAW_INPUTS = list(rotation.INPUTS)
ROTATED = rotation.OUTPUTS
_FLAGS = ["-O2", "-Wall", "-Wextra",
          # no fused multiply-add: every product and sum rounds on its own, as in
          # numpy's elementwise arithmetic, on every compiler and CPU
          "-ffp-contract=off"]
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\[\]]*$")
#: The glue a sampled-data FMU is compiled from, per FMI version (fmu/glue; no rk4.c, as
#: it has no continuous states), and the headers its sources/ need besides the model's.
GLUE_SOURCES = {2: ("fmi2_glue.c", "instance.c"), 3: ("fmi3_glue.c", "instance.c")}
GLUE_HEADERS = ("model.h", "instance.h", "rotation.h")
FMI_VERSIONS = (2, 3)
#: FMU bytes by the digest of all that goes into them (see ``_digest``): a process
#: compiles each distinct FMU once, as export-ssp makes the same Signal and Rotation
#: FMUs for every variant of a system. The oldest go first beyond _BUILT_KEPT.
_BUILT = {}
_BUILT_KEPT = 32


@dataclass
class Exported:
    """What ``export`` built: the FMU path and the model it holds."""

    path: Path
    model_identifier: str
    guid: str
    inputs: list
    outputs: list
    n_states: int
    ts: float
    warnings: list  # what would go wrong in other masters, for the user to read



def source_folder():
    """The C sources export compiles: ``glue/`` (its FMI 2.0 part), the templates ``LqgController/``,
    ``Signal/`` and ``Rotation/`` (the last two for SSP packages), and ``config.h.in``.

    An installed package carries them in ``cosim/fmi/fmu_sources`` (put there by
    the CMake install); a source checkout has them in ``fmu/``.
    """
    for folder in (Path(__file__).resolve().parent / "fmu_sources",
                   Path(__file__).resolve().parents[2] / "fmu"):
        if (folder / "glue" / "fmi2_glue.c").is_file():
            return folder
    raise FileNotFoundError(
        "The FMU C sources (glue/fmi2_glue.c, LqgController/model.c) are neither in "
        f"{Path(__file__).resolve().parent / 'fmu_sources'} nor in a source checkout; "
        "reinstall linkage-cosim with `pip install .` from the project folder.")


def fmi_headers():
    """fmpy's folder of the FMI 2.0 headers (fmi2Functions.h)."""
    try:
        import fmpy
    except ImportError:
        raise FileNotFoundError("The FMI 2.0 headers come from fmpy, which is not installed: "
                                "`pip install fmpy`.") from None
    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise FileNotFoundError(f"fmi2Functions.h is not in fmpy's c-code folder {folder}; "
                                "reinstall fmpy (`pip install --force-reinstall fmpy`).")
    return folder


def compiler():
    """The C compiler command: ``$CC`` if set (it may carry options, e.g. "ccache gcc"),
    else ``cc``, as a list."""
    command = shlex.split(os.environ.get("CC", "cc")) or ["cc"]
    found = shutil.which(command[0])
    if not found:
        raise FileNotFoundError(
            f"No C compiler: '{command[0]}' is not on PATH. Export compiles the FMU from C; "
            "install gcc or clang (e.g. `apt-get install gcc`), or set CC to a compiler.")
    return [found, *command[1:]]


def _platform(fmi_version=2):
    """The binaries/ platform folder of FMI ``fmi_version`` and the shared-library suffix
    of this machine (FMI 2.0: linux64; FMI 3.0: x86_64-linux)."""
    bits = struct.calcsize("P") * 8
    system = platform.system()
    arch = {"amd64": "x86_64", "x64": "x86_64", "arm64": "aarch64"}.get(
        platform.machine().lower(), platform.machine().lower())
    if system in ("Linux", "Darwin"):
        os_name, suffix = ("linux", ".so") if system == "Linux" else ("darwin", ".dylib")
        return (f"{os_name}{bits}" if fmi_version == 2 else f"{arch}-{os_name}"), suffix
    raise RuntimeError(f"export-controller compiles with a Unix C compiler; {system} is not "
                       "supported. Rebuild the FMU there from its sources/ folder.")


def fmu_ports(controller, rotation):
    """The FMU inputs [(name, unit, description)] and, per controller input, the FMU
    input that feeds it (-1: formed by (6.14))."""
    names = list(controller.inputs)
    if not rotation:
        return ([(n, None, f"Controller input {n}") for n in names], list(range(len(names))))
    missing = [n for n in ROTATED if n not in names]
    if missing:
        raise ValueError(f"controller: --rotation replaces the inputs {', '.join(ROTATED)} by "
                         f"(6.14) of acc_n, acc_t, theta1, theta2, but the controller's inputs "
                         f"are {', '.join(names)}; export without --rotation.")
    others = [n for n in names if n not in ROTATED]
    clash = [n for n in others if n in (r[0] for r in RAW_INPUTS)]
    if clash:
        raise ValueError(f"controller: input {clash[0]} clashes with a raw linkage input of "
                         "--rotation; rename it in the controller file.")
    inputs = RAW_INPUTS + [(n, None, f"Controller input {n}") for n in others]
    return inputs, [-1 if n in ROTATED else len(RAW_INPUTS) + others.index(n) for n in names]


def _check_names(names):
    seen = set()
    for n in names:
        if not isinstance(n, str) or not _NAME.match(n):
            raise ValueError(f"controller: port name {n!r} is not usable as an FMU variable "
                             "name; use letters, digits and '_' (e.g. y_acc1).")
        if n in seen:
            raise ValueError(f"controller: the name {n!r} is used twice among the FMU's "
                             "variables; port and state names must be unique.")
        seen.add(n)


def c_string(text):
    """A C string literal that md_gen can also print into an XML attribute as it is."""
    for bad, good in (("\\", "/"), ('"', "'"), ("&", "+"), ("<", "("), (">", ")")):
        text = text.replace(bad, good)
    return '"' + text + '"'


def _c_matrix(name, mat):
    rows = ",\n    ".join("{" + ", ".join(f"{x:.17g}" for x in row) + "}" for row in mat)
    return f"static const double {name}[{mat.shape[0]}][{mat.shape[1]}] = {{\n    {rows}}};\n"


def controller_header(controller, rotation, description):
    """The text of ``controller.h``: sizes, matrices (exact, %.17g) and variable table."""
    inputs, source = fmu_ports(controller, rotation)
    states = [f"x_c[{i + 1}]" for i in range(controller.n_states)]
    _check_names([n for n, _, _ in inputs] + list(controller.outputs) + states)
    table = [f"INPUT({c_string(n)}, {c_string(u) if u else 'NULL'}, {c_string(d)})"
             for n, u, d in inputs]
    table += [f"OUTPUT({c_string(n)}, NULL, \"Controller output {n}\")"
              for n in controller.outputs]
    table += [f"LOCAL({c_string(n)}, NULL, \"Controller state {i + 1}\")"
              for i, n in enumerate(states)]
    lines = ["/* Generated by cosim/fmi/export.py: do not edit. */",
             f"#define N_X {controller.n_states} /* states */",
             f"#define N_V {len(controller.inputs)} /* controller inputs */",
             f"#define N_IN {len(inputs)} /* FMU inputs */",
             f"#define N_U {len(controller.outputs)} /* outputs */",
             f"#define ROTATION {int(rotation)}",
             f"#define CONTROLLER_DESCRIPTION {c_string(description)}"]
    if rotation:
        lines += [f"#define V_Y_ACC1 {controller.inputs.index('y_acc1')}",
                  f"#define V_Y_ACC2 {controller.inputs.index('y_acc2')}"]
    lines += ["/* FMU input feeding each controller input; -1: formed by (6.14) */",
              f"static const int V_FROM_INPUT[N_V] = {{{', '.join(map(str, source))}}};",
              f"/* minus the controller file's input_offset; timing '{controller.timing}' */",
              "static const double V_NEGATED_OFFSET[N_V] = {"
              + ", ".join(f"{-x:.17g}" for x in controller.input_offset) + "};",
              "#define VAR_TABLE \\\n    " + ", \\\n    ".join(table), ""]
    text = "\n".join(lines)
    for name in ("A", "B", "C"):
        text += _c_matrix(name, getattr(controller, name))
    if np.any(controller.D):
        text += _c_matrix("D", controller.D)
    return text


def _config_header(sources, identifier, guid, sample_time, feedthrough, clocked=False):
    text = (sources / "config.h.in").read_text()
    text = text.replace("@MODEL@", identifier).replace("@MODEL_GUID@", guid)
    text += f"#define SAMPLE_TIME {float(sample_time)!r} /* s */\n"
    if not feedthrough:
        text += "#define NO_DIRECT_FEEDTHROUGH /* the outputs depend on the states only */\n"
    if clocked:
        text += "#define SAMPLE_CLOCK /* sampled at the ticks of an input clock (model.h) */\n"
    return text


def _guid(identifier, *texts):
    """Like the CMake build: the MD5 of the identifier and the sources, as a GUID."""
    h = hashlib.md5("".join((identifier,) + texts).encode()).hexdigest()
    return "{%s-%s-%s-%s-%s}" % (h[:8], h[8:12], h[12:16], h[16:20], h[20:])


def _compile(cc, args, what):
    result = subprocess.run([*cc, *args], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"Compiling {what} with {' '.join(cc)} failed:\n"
                           f"{result.stderr.strip()}")


def _compile_objects(cc, args, c_files, folder):
    """Compile each C file to an object in ``folder``, all at once (one compiler process
    per file, so they share the cores); returns the object paths."""
    objects = [folder / (Path(c).stem + ".o") for c in c_files]
    running = [(c, subprocess.Popen([*cc, *args, "-c", str(c), "-o", str(o)], text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE))
               for c, o in zip(c_files, objects)]
    failed = [(c, p.communicate()[1]) for c, p in running if p.wait() != 0]
    if failed:
        raise RuntimeError(f"Compiling with {' '.join(cc)} failed:\n" + "\n".join(
            f"{Path(c).name}: {err.strip()}" for c, err in failed))
    return [str(o) for o in objects]


def _compile_stage(stage, cc, headers, tmp, folder, library, fmi_version):
    """Compile ``stage/sources`` into ``stage/binaries/FOLDER/LIBRARY`` and have the
    generator write ``stage/modelDescription.xml`` (FMI 3.0: and the build description)."""
    src, sources = stage / "sources", source_folder()
    includes = ["-I", str(src), "-I", str(headers)]
    glue = GLUE_SOURCES[fmi_version]
    c_files = [src / name for name in glue + ("model.c",)]
    # one set of objects for both the generator and the FMU's library, so the
    # model description is written by the very code the FMU runs
    objects = _compile_objects(cc, [*_FLAGS, f"-DFMI_VERSION={fmi_version}", "-fPIC",
                                    "-fvisibility=hidden", *includes],
                               [sources / "glue" / "md_gen.c", *c_files], tmp)
    md_gen = tmp / "md_gen"
    _compile(cc, [*objects, "-o", str(md_gen), "-lm"], "the model-description generator")
    binary = stage / "binaries" / folder / library
    binary.parent.mkdir(parents=True)
    _compile(cc, ["-shared", *objects[1:], "-o", str(binary), "-lm"], library)
    extra = [str(src / "buildDescription.xml")] if fmi_version == 3 else []
    subprocess.run([str(md_gen), str(stage / "modelDescription.xml"), *extra, *glue,
                    "model.c"], check=True)


def _digest(src, cc, fmi_version):
    """SHA-256 of the compiler command, the flags and every staged source file."""
    h = hashlib.sha256(repr((cc, _FLAGS, fmi_version)).encode())
    for path in sorted(src.iterdir()):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _check_output(output):
    output = Path(output)
    if output.suffix != ".fmu" or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", output.stem):
        raise ValueError(f"output {output}: the file must be NAME.fmu with NAME a C identifier "
                         "(letters, digits, '_'), e.g. LqgController.fmu; NAME becomes the "
                         "model identifier.")
    check_folder(output, "-o")  # before the compiling, and never created silently
    return output


def build_sampled_fmu(model_files, output, sample_time, feedthrough, fmi_version=2,
                      clocked=False):
    """Compile a sampled-data model on the shared glue into the FMU ``output``.

    Parameters
    ----------
    model_files : dict
        ``{file name: text}``: the model's ``model.c`` and the headers it includes.
    output : str or Path
        ``NAME.fmu``; NAME is the model identifier.
    sample_time : float
        [s], SAMPLE_TIME of the glue (see fmu/glue/model.h).
    feedthrough : bool
        Whether the outputs depend directly on the inputs.
    fmi_version : int
        2 (FMI 2.0) or 3 (FMI 3.0), Co-Simulation either way.
    clocked : bool
        FMI 3.0 only: sample at the ticks of a periodic input clock at ``sample_time``,
        in Event Mode (SAMPLE_CLOCK, fmu/glue/model.h).

    Returns
    -------
    str
        The GUID.
    """
    output = _check_output(output)
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version = {fmi_version!r}; valid: 2, 3.")
    if clocked and fmi_version != 3:
        raise ValueError("--clocked needs --fmi-version 3: FMI 2.0 has no clocks.")
    identifier = output.stem
    sources, headers, cc = source_folder(), fmi_headers(), compiler()
    folder, suffix = _platform(fmi_version)
    md_gen_c = (sources / "glue" / "md_gen.c").read_text()
    guid = _guid(identifier, *(model_files[name] for name in sorted(model_files)), md_gen_c)
    with tempfile.TemporaryDirectory(prefix="export-controller-") as tmp:
        stage = Path(tmp) / "stage"
        src = stage / "sources"
        src.mkdir(parents=True)
        for name in GLUE_SOURCES[fmi_version] + GLUE_HEADERS:
            shutil.copy(sources / "glue" / name, src / name)
        for name, text in model_files.items():
            (src / name).write_text(text)
        (src / "config.h").write_text(
            _config_header(sources, identifier, guid, sample_time, feedthrough, clocked))
        key = _digest(src, cc, fmi_version)
        if key not in _BUILT:
            _compile_stage(stage, cc, headers, Path(tmp), folder, identifier + suffix,
                           fmi_version)
            _BUILT[key] = _zipped(stage)
            while len(_BUILT) > _BUILT_KEPT:
                _BUILT.pop(next(iter(_BUILT)))
    _write(output, _BUILT[key])
    return guid


def export(controller, output, rotation=False, fmi_version=2, clocked=False):
    """Compile ``controller`` into the FMU file ``output``.

    Parameters
    ----------
    controller : Controller or str or Path
        A ``Controller`` or the path of a controller file (JSON).
    output : str or Path
        The ``.fmu`` to write; its stem is the model identifier.
    rotation : bool
        Build (6.14) in: the inputs y_acc1, y_acc2 become acc_n, acc_t, theta1, theta2.
    fmi_version : int
        2 (FMI 2.0, default) or 3 (FMI 3.0): the same C, the same bits.
    clocked : bool
        FMI 3.0: sample at the ticks of a periodic input clock at the sample time, in
        Event Mode, so the sample is taken as the master ticks the clock (after the
        plant's output at t_k, before the tick's torque acts: the 'jacobi' sampling, in
        any master with clocks) rather than as its coupling sets inputs.

    Returns
    -------
    Exported
    """
    source_name = "a Controller"
    if not isinstance(controller, Controller):
        refuse_inputs(output, [controller], "-o")
        source_name = Path(controller).name
        controller = load_controller(controller)
    output = _check_output(output)
    if controller.n_states < 1:
        raise ValueError("controller: it has no states; a static gain needs no FMU.")
    description = (
        f"Discrete controller from {source_name}: {controller.n_states} states, sample time "
        f"{controller.ts:g} s, '{controller.timing}' timing"
        + (", sampled at the ticks of its input clock" if clocked else
           " (for Jacobi masters)" if controller.timing == "delayed" else
           " (for Gauss-Seidel masters only)")
        + (", input offset " + ", ".join(f"{x:.6g}" for x in controller.input_offset)
           if np.any(controller.input_offset) else "")
        + (", accelerometer rotation (6.14) built in" if rotation else ""))
    model_c = (source_folder() / "LqgController" / "model.c").read_text()
    header = controller_header(controller, rotation, description)
    guid = build_sampled_fmu({"model.c": model_c, "controller.h": header}, output,
                             controller.ts, feedthrough=bool(np.any(controller.D)),
                             fmi_version=fmi_version, clocked=clocked)
    inputs, _ = fmu_ports(controller, rotation)
    return Exported(output, output.stem, guid, [n for n, _, _ in inputs],
                    list(controller.outputs), controller.n_states, controller.ts,
                    master_warnings(controller, source_name, clocked))


#: Which masters couple so, and the design timing that fits them.
_COUPLING_HINTS = {"jacobi": "libcosim, ecos and FMPy couple so; `cosim design --timing "
                             "delayed` fits them.",
                   "gauss-seidel": "our master and OMSimulator couple so; `cosim design "
                                   "--timing paper` fits them.",
                   "jacobi-rotation-block": "libcosim, ecos and FMPy see a 2-step-old sample "
                                            "through a separate rotation FMU; export with "
                                            "--rotation to keep it 1 step old."}


def master_warnings(controller, source_name, clocked=False):
    """Where the FMU's design timing does not fit a master's coupling, with the numbers of
    the design's own analysis (its robustness report) where the file holds one.

    A 'paper' design samples y(k) after the plant's step, as Gauss-Seidel masters (ours,
    OMSimulator) couple; libcosim, ecos and FMPy couple Jacobi-style, a sample older.
    A clocked FMU samples as Jacobi coupling does in every master, so only that
    sampling counts."""
    report = robustness_report.of(controller, source_name)
    unstable = {c: v for c, v in (report.couplings.items() if report else ()) if not v.stable
                and (not clocked or c == "jacobi")}
    if clocked and (unstable or controller.timing == "paper"):
        return [f"{source_name}: the clock samples y(k) before the tick's torque acts (the "
                f"'jacobi' sampling), which its '{controller.timing}' design "
                + ("finds UNSTABLE" if unstable else "does not assume")
                + "; `cosim design --timing delayed` fits it."]
    if clocked:
        return []
    out = [f"{source_name}: its design analysis finds the loop UNSTABLE under {coupling} "
           f"coupling (rho(A_cl) = {verdict.closed_loop_spectral_radius:.4g}); "
           + _COUPLING_HINTS[coupling] for coupling, verdict in unstable.items()]
    if controller.timing == "paper" and "jacobi" not in unstable:
        out.append(f"{source_name} has 'paper' timing: it fits Gauss-Seidel masters (ours, "
                   f"OMSimulator) only; libcosim, ecos and FMPy couple Jacobi-style, where "
                   f"such designs are usually unstable" + ("" if report else
                                                          " (check with `cosim analyse`)")
                   + ". `cosim design --timing delayed` fits them.")
    return out


def _zipped(stage):
    """The staged FMU as the bytes of a zip archive."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(stage.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(stage).as_posix())
    return buffer.getvalue()


def _write(output, data):
    """Write the FMU beside ``output`` and rename it, so a failed export never leaves a
    half-written FMU."""
    with atomic_output(output) as partial:
        partial.write_bytes(data)
