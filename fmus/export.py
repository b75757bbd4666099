"""Export a native ldevsim unit class as an FMI 2.0 co-simulation FMU (pythonfmu).

``build_fmu(FmuSpec("Motor", "components.motor:Motor"), out_dir)`` writes ``out_dir/Motor.fmu``:

1. The sources the unit needs are collected (``fmus.sources.collect_sources``: its module and the
   vendored modules it imports, their data files, the fresh compiled physics modules).
2. A source hash (SHA-256) is taken over everything that goes into the FMU: those files, the
   slave template (``fmus/runtime.py``), this exporter and the source collector, the C shim's source and compiler, the
   recorded interpreter, pythonfmu's files and binaries.  The
   FMU's GUID is a UUID-5 of that hash, and ``resources/ldevsim_build.json`` records it:
   ``fmus.plant`` compares it with the current sources to tell a stale FMU.
3. pythonfmu builds the FMU from a slave script made from ``fmus/runtime.py`` (it wraps the
   same unit class: the physics is written once) with ``resources/ldevsim_src/`` holding the
   collected sources.  pythonfmu instantiates the slave once to write its model description;
   the variables it reports (names, value references, causality, variability) are checked
   against the unit's declaration.
4. The model description is rewritten from the unit's declaration: units with their
   ``<UnitDefinitions>`` (SI base-unit exponents), start values that round-trip exactly,
   descriptions, a DefaultExperiment, ModelStructure Outputs with the direct-feedthrough
   dependencies of ``depends_on`` and the InitialUnknowns; no generation timestamp.
5. With a C compiler, the linux64 binary becomes the shim of ``fmus/shim.c`` (pythonfmu's own
   binary renamed ``<id>.pythonfmu.so`` beside it, ``resources/ldevsim_python.txt`` naming the
   libpython and interpreter of the build): FMI error statuses instead of pythonfmu's crashing
   fmi2Fatal, and loading into a plain C host.  Without one, pythonfmu's binary alone.
6. The archive is rewritten reproducibly: entries sorted by name, fixed dates (1980-01-01),
   fixed permissions, deflate level 9.  Same sources -> byte-identical FMU.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import json
import logging
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable
from xml.etree import ElementTree as ET

from .siunits import BASE, UnitError, base_unit
from .sources import VENDORED, ExportError, collect_sources

log = logging.getLogger(__name__)

#: bump when the FMU layout changes in a way the file hashes do not show
FORMAT = "ldevsim-fmu-1"
SRC_DIR = "ldevsim_src"
MANIFEST = "resources/ldevsim_build.json"
_HERE = Path(__file__).resolve().parent
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class FmuSpec:
    """One FMU to build: its model identifier (also the file stem) and the unit class."""

    name: str            # e.g. "Motor"
    unit: str            # "package.module:Class", e.g. "components.motor:Motor"

    @property
    def module(self) -> str:
        return self.unit.partition(":")[0]

    @property
    def cls(self) -> str:
        return self.unit.partition(":")[2]

    def unit_class(self) -> type:
        return getattr(importlib.import_module(self.module), self.cls)


@dataclass(frozen=True)
class BuildResult:
    path: Path
    source_hash: str
    seconds: float
    size: int


# ------------------------------------------------------------------------ sources
def _pythonfmu_files() -> dict[str, Path]:
    import pythonfmu

    here = Path(pythonfmu.__file__).resolve().parent
    files = {f"pythonfmu/{f.name}": f for f in sorted(here.glob("*.py"))}
    for f in sorted((here / "resources" / "binaries").rglob("*")):
        if f.is_file():
            files[f"binaries/{f.relative_to(here / 'resources' / 'binaries').as_posix()}"] = f
    return files


def source_hash(spec: FmuSpec, sources: dict[str, Path] | None = None) -> str:
    """SHA-256 (hex) of everything that determines the FMU's bytes."""
    import pythonfmu

    sources = collect_sources(spec.module) if sources is None else sources
    h = hashlib.sha256()

    def add(label: str, data: bytes) -> None:
        h.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)

    add("format", FORMAT.encode())
    add("spec", f"{spec.name}={spec.unit}".encode())
    add("pythonfmu", pythonfmu.__version__.encode())
    add("zlib", zipfile.zlib.ZLIB_VERSION.encode())
    for name in ("runtime.py", "export.py", "sources.py", "siunits.py", "shim.c"):
        add(f"fmus/{name}", (_HERE / name).read_bytes())
    cc = _compiler()
    add("shim-compiler", (" ".join(cc[1]) + "\n" + cc[2] + "\n" + " ".join(SHIM_FLAGS)).encode() if cc else b"none")
    add("python", python_record())
    for rel, path in sources.items():
        add(f"src/{rel}", path.read_bytes())
    for rel, path in _pythonfmu_files().items():
        add(f"pythonfmu/{rel}", path.read_bytes())
    return h.hexdigest()


def guid_of(digest: str) -> str:
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"urn:ldevsim:fmu:{digest}"))


def script_name(spec: FmuSpec, digest: str) -> str:
    """Module name of the slave script: unique per build, so that two different builds of one
    model can live in one process (pythonfmu imports the script by this name)."""
    return f"ldevsim_{spec.name.lower()}_{digest[:12]}"


def slave_script(spec: FmuSpec, digest: str, description: str) -> str:
    """The slave script: fmus/runtime.py with its CONFIG and class lines filled in."""
    text = (_HERE / "runtime.py").read_text(encoding="utf-8")
    config = dict(module=spec.module, cls=spec.cls, source_hash=digest, guid=guid_of(digest), src=SRC_DIR,
                  packages=list(VENDORED), description=description)
    replacements = {"CONFIG = None": f"CONFIG = {config!r}",
                    "class UnitSlave(Fmi2Slave):": f"class {spec.name}(Fmi2Slave):"}
    lines = text.splitlines(keepends=True)
    for old, new in replacements.items():
        hits = [k for k, line in enumerate(lines) if line.startswith(old)]
        if len(hits) != 1:
            raise ExportError(f"fmus/runtime.py must have exactly one line starting with {old!r}")
        k = hits[0]
        lines[k] = new + lines[k][len(old):]
    header = f"# Slave script of {spec.name}.fmu, generated by ldevsim fmus.export from fmus/runtime.py.\n"
    return header + "".join(lines)


# ------------------------------------------------------------------------- C shim
#: compiler flags of the shim (fmus/shim.c): no debug info and stripped, so no build path is recorded
# -z nodelete: a host that dlcloses and reopens the FMU while an instance lives (Ecos 0.7.2 does,
# for a second instance of the same file) must not reset the shim's instance count
SHIM_FLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-g0", "-s", "-Wall", "-Wl,-z,nodelete")


def _compiler() -> tuple[str, tuple[str, ...], str] | None:
    """(path, command, version banner) of the C compiler for the shim ($CC or gcc/cc), or None."""
    return _compiler_of(os.environ.get("CC", ""), os.environ.get("PATH", ""))


@functools.lru_cache(maxsize=8)
def _compiler_of(cc: str, search_path: str) -> tuple[str, tuple[str, ...], str] | None:
    """``_compiler()`` for this $CC and $PATH: asked once per process (every FMU freshness check
    hashes the compiler's banner, and running ``gcc --version`` takes a few ms)."""
    cmd = tuple(shlex.split(cc)) or ()
    if not cmd:
        found = shutil.which("gcc") or shutil.which("cc")
        if not found:
            return None
        cmd = (found,)
    try:
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return cmd[0], cmd, out.stdout.splitlines()[0] if out.stdout else ""


def python_record() -> bytes:
    """resources/ldevsim_python.txt: the libpython and the interpreter the shim starts in a host
    without Python (line 1, line 2), recorded from the building interpreter."""
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    lib = str(Path(libdir) / soname) if libdir and soname and sysconfig.get_config_var("Py_ENABLE_SHARED") else ""
    return f"{lib}\n{sys.executable}\n".encode()


@functools.lru_cache(maxsize=4)
def _compile_shim(source: bytes) -> bytes | None:
    cc = _compiler()
    if cc is None or sys.platform != "linux":
        return None
    with tempfile.TemporaryDirectory(prefix="ldevsim-shim-") as tmp:
        src, out = Path(tmp) / "shim.c", Path(tmp) / "shim.so"
        src.write_bytes(source)
        proc = subprocess.run([*cc[1], *SHIM_FLAGS, "-o", str(out), str(src), "-ldl", "-lpthread"],
                              capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise ExportError(f"compiling fmus/shim.c failed: {proc.stderr.strip()}")
        return out.read_bytes()


def shim_binary() -> bytes | None:
    """The compiled shim (None without a C compiler: the FMU then ships pythonfmu's binary alone)."""
    return _compile_shim((_HERE / "shim.c").read_bytes())


# ---------------------------------------------------------------- model description
def _fmt_start(v: Any, type_: str) -> str:
    if type_ == "Real":
        return repr(float(v))
    if type_ == "Integer":
        return str(int(v))
    if type_ == "Boolean":
        return "true" if v else "false"
    return str(v)


def _unit_definitions(variables: Iterable[Any], problems: list[str]) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    units = sorted({v.unit for v in variables if v.type == "Real" and v.unit})
    for name in units:
        try:
            exps, factor = base_unit(name)
        except UnitError as exc:
            problems.append(str(exc))
            continue
        u = ET.SubElement(node, "Unit", name=name)
        attrs = {k: str(exps[k]) for k in BASE if exps.get(k)}
        if factor != 1.0:
            attrs["factor"] = repr(factor)
        ET.SubElement(u, "BaseUnit", attrs)
    return node


def model_description(spec: FmuSpec, unit_cls: type, digest: str, pfmu_xml: bytes, version: str) -> bytes:
    """The complete modelDescription.xml of the FMU (see the module docstring)."""
    variables = list(unit_cls.VARIABLES)
    pf = ET.fromstring(pfmu_xml)
    _check_pythonfmu_variables(pf, variables)
    problems: list[str] = []
    doc = (unit_cls.__doc__ or spec.name).strip().splitlines()[0].strip()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": spec.name, "guid": guid_of(digest), "description": doc,
        "version": version, "generationTool": f"ldevsim fmus.export ({FORMAT}) with {pf.get('generationTool')}",
        "variableNamingConvention": "flat", "numberOfEventIndicators": "0"})
    cs = pf.find("CoSimulation")
    ET.SubElement(root, "CoSimulation", dict(cs.attrib))
    root.append(_unit_definitions(variables, problems))
    cats = pf.find("LogCategories")
    if cats is not None:
        root.append(cats)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.01")
    mv = ET.SubElement(root, "ModelVariables")
    index = {}
    for k, v in enumerate(variables):
        if v.vr != k:
            raise ExportError(f"{spec.unit}: variable {v.name!r} has value reference {v.vr}, expected {k}")
        index[v.name] = k + 1
        attrs = {"name": v.name, "valueReference": str(v.vr)}
        if v.description:
            attrs["description"] = v.description
        attrs["causality"] = v.causality
        attrs["variability"] = v.variability
        if v.initial:
            attrs["initial"] = v.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs = {}
        if v.type == "Real" and v.unit:
            tattrs["unit"] = v.unit
        if v.causality in ("parameter", "input") or v.initial in ("exact", "approx"):
            if v.start is None:
                problems.append(f"{v.name}: a {v.causality} needs a start value")
            else:
                tattrs["start"] = _fmt_start(v.start, v.type)
        elif v.type != "Real" and v.unit not in ("", "1"):
            problems.append(f"{v.name}: only Real variables carry a unit in FMI 2.0 ({v.type} has {v.unit!r})")
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        node = ET.SubElement(ms, "Outputs")
        for v in outputs:
            deps = v.depends_on
            attrs = {"index": str(index[v.name])}
            if deps is not None:
                bad = [d for d in deps if d not in index or variables[index[d] - 1].causality != "input"]
                if bad:
                    problems.append(f"{v.name}: depends_on names {bad}, which are not inputs")
                attrs["dependencies"] = " ".join(str(index[d]) for d in deps if d in index)
            ET.SubElement(node, "Unknown", attrs)
        # InitialUnknowns: every output (initial="calculated"); in initialization mode an output may
        # depend on any input and parameter (update_outputs), so no 'dependencies' (= all knowns).
        node = ET.SubElement(ms, "InitialUnknowns")
        for v in outputs:
            if v.initial in ("approx", "calculated"):
                ET.SubElement(node, "Unknown", {"index": str(index[v.name])})
    if problems:
        raise ExportError(f"cannot export {spec.unit}: " + "; ".join(problems))
    ET.indent(root, "  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _check_pythonfmu_variables(pf: ET.Element, variables: list[Any]) -> None:
    """pythonfmu numbered the variables by registration order: check they are the unit's."""
    got = [(sv.get("name"), int(sv.get("valueReference")), sv.get("causality"), sv.get("variability"),
            sv[0].tag) for sv in pf.iter("ScalarVariable")]
    want = [(v.name, v.vr, v.causality, v.variability, v.type) for v in variables]
    if got != want:
        diff = next((g, w) for g, w in zip(got + [None] * len(want), want + [None] * len(got)) if g != w)
        raise ExportError(f"pythonfmu's variables differ from the unit's declaration: got {diff[0]}, want {diff[1]}")


# ------------------------------------------------------------------------ archive
def write_reproducible_zip(path: Path, entries: dict[str, bytes]) -> None:
    """Write ``entries`` to a zip at ``path`` (atomically): sorted, fixed dates and permissions."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w") as zf:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
                info.create_system = 3
                info.external_attr = (0o100755 if name.startswith("binaries/") else 0o100644) << 16
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, entries[name], compresslevel=9)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def read_manifest(fmu: Path) -> dict[str, Any] | None:
    """The build manifest of an FMU made here (None if the file is not one, or unreadable)."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(MANIFEST))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


# -------------------------------------------------------------------------- build
def build_fmu(spec: FmuSpec, out_dir: str | Path) -> BuildResult:
    """Build ``out_dir/<spec.name>.fmu`` from the unit class (see the module docstring)."""
    from pythonfmu import FmuBuilder

    import master

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    unit_cls = spec.unit_class()
    sources = collect_sources(spec.module)
    digest = source_hash(spec, sources)
    doc = (unit_cls.__doc__ or spec.name).strip().splitlines()[0].strip()
    modname = script_name(spec, digest)
    with tempfile.TemporaryDirectory(prefix="ldevsim-fmu-build-") as tmp:
        stage = Path(tmp) / "stage"
        (stage / SRC_DIR).mkdir(parents=True)
        script = stage / f"{modname}.py"
        script.write_text(slave_script(spec, digest, doc), encoding="utf-8")
        for rel, path in sources.items():
            dest = stage / SRC_DIR / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, dest)
        raw = Path(tmp) / "raw" / f"{spec.name}.fmu"
        path_before = list(sys.path)
        dont_write = sys.dont_write_bytecode
        sys.dont_write_bytecode = True
        try:
            FmuBuilder.build_FMU(script, dest=raw, project_files=[stage / SRC_DIR])
        except LdevsimError:
            raise
        except Exception as exc:
            raise ExportError(f"pythonfmu could not build {spec.name}.fmu: {type(exc).__name__}: {exc}") from exc
        finally:
            sys.dont_write_bytecode = dont_write
            sys.path[:] = path_before              # pythonfmu leaves the script folder on sys.path
            sys.modules.pop(modname, None)
        with zipfile.ZipFile(raw) as zf:
            entries = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    expected = {f"resources/{modname}.py", "resources/slavemodule.txt", "modelDescription.xml",
                f"binaries/linux64/{spec.name}.so"}
    missing = expected - set(entries)
    if missing:
        raise ExportError(f"pythonfmu's {spec.name}.fmu lacks {sorted(missing)}")
    shim = shim_binary()
    if shim is not None:                          # fmus/shim.c wraps pythonfmu's binary
        so = f"binaries/linux64/{spec.name}.so"
        entries[f"binaries/linux64/{spec.name}.pythonfmu.so"] = entries.pop(so)
        entries[so] = shim
        entries["resources/ldevsim_python.txt"] = python_record()
    else:
        log.warning("no C compiler: %s.fmu ships pythonfmu's binary without the shim (errors are not "
                    "reported as fmi2Error, and a host without Python cannot load it)", spec.name)
    entries["modelDescription.xml"] = model_description(spec, unit_cls, digest, entries["modelDescription.xml"],
                                                        master.__version__)
    manifest = {"format": FORMAT, "fmu": spec.name, "unit": spec.unit, "source_hash": digest,
                "guid": guid_of(digest), "slave_module": modname, "shim": shim is not None,
                "files": {rel: hashlib.sha256(p.read_bytes()).hexdigest() for rel, p in sources.items()}}
    entries[MANIFEST] = (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode()
    dest = out_dir / f"{spec.name}.fmu"
    write_reproducible_zip(dest, entries)
    return BuildResult(dest, digest, time.perf_counter() - t0, dest.stat().st_size)
