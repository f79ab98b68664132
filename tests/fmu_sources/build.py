"""Build the master tests' FMUs with pythonfmu and give them correct dependencies.

pythonfmu 0.7.0 writes ``<Unknown index=".."/>`` without ``dependencies``, which
FMI 2.0 reads as "depends on all inputs"; we patch the real direct
dependencies in, so the master's loop detection sees what the models do.

pythonfmu's wrapper binary is then replaced by ours (``fmus.wrapper.install_wrapper``),
as in the built-in FMUs.

Run as a script (``python build.py OUTDIR``) in a subprocess: the pythonfmu
builder imports each script, which must not happen in the test process that
later loads the FMUs (module-name collisions).
"""
from __future__ import annotations

import shutil
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

#: name -> (script, builder options, {output: [inputs it depends on directly]})
FMUS = {
    "Ramp": ("Ramp.py", {}, {"y": [], "steps": []}),
    "Gain": ("Gain.py", {"canGetAndSetFMUstate": True}, {"y": ["u"]}),
    "Sum": ("Sum.py", {"canGetAndSetFMUstate": True}, {"y": ["u1", "u2"]}),
    "Lag": ("Lag.py", {"canGetAndSetFMUstate": True}, {"x": []}),
    "FailAfter": ("FailAfter.py", {}, {"y": ["u"]}),
}


def patch_dependencies(fmu: Path, deps: dict[str, list[str]]) -> None:
    """Rewrite ``ModelStructure/Outputs`` of ``fmu`` in place with explicit dependencies."""
    with zipfile.ZipFile(fmu) as zf:
        items = {info.filename: zf.read(info.filename) for info in zf.infolist()}
    root = ET.fromstring(items["modelDescription.xml"])
    index = {v.get("name"): i + 1 for i, v in enumerate(root.find("ModelVariables"))}
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs:
        name = next(n for n, i in index.items() if i == int(unknown.get("index")))
        if name in deps:
            unknown.set("dependencies", " ".join(str(index[d]) for d in deps[name]))
            unknown.set("dependenciesKind", " ".join("dependent" for _ in deps[name]))
    items["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in items.items():
            zf.writestr(name, data)
    tmp.replace(fmu)


def build_all(dest: Path) -> dict[str, Path]:
    """Build every test FMU into ``dest``; returns ``{name: path}``."""
    from pythonfmu.builder import FmuBuilder

    from fmus.wrapper import compile_wrapper, install_wrapper

    dest.mkdir(parents=True, exist_ok=True)
    paths = {}
    with tempfile.TemporaryDirectory() as binaries:
        binary = compile_wrapper(Path(binaries) / "wrapper.so")
        for name, (script, options, deps) in FMUS.items():
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp) / script
                shutil.copy2(HERE / script, src)
                fmu = FmuBuilder.build_FMU(src, dest=dest, **options)
            patch_dependencies(Path(fmu), deps)
            paths[name] = install_wrapper(Path(fmu), binary=binary)
    return paths


if __name__ == "__main__":
    for name, path in build_all(Path(sys.argv[1])).items():
        print(name, path)
