"""Shared helpers of the master tests: build the test FMUs once per process,
and write scenarios compactly with the spec dataclasses."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from cosim.spec import ComponentSpec, Connection, Experiment, OutputSpec, Scenario, VariableRef

HERE = Path(__file__).resolve().parent
_CACHE: dict[str, Path] = {}


def get_fmus(base: Path) -> dict[str, Path]:
    """``{name: path}`` of the test FMUs, built into ``base`` on first use.

    The build runs in a subprocess so the pythonfmu builder's imports of the
    model scripts never land in this process's ``sys.modules``.
    """
    if not _CACHE:
        subprocess.run([sys.executable, str(HERE / "build.py"), str(base)], check=True,
                       capture_output=True, text=True)
        for path in Path(base).glob("*.fmu"):
            _CACHE[path.stem] = path
    return dict(_CACHE)


def ref(text: str) -> VariableRef:
    comp, var = text.split(".", 1)
    return VariableRef(comp, var)


def conn(src: str, dst: str, factor: float = 1.0, offset: float = 0.0) -> Connection:
    return Connection(ref(src), ref(dst), factor, offset)


def comp(name: str, fmu: str, step_multiple: int = 1, **parameters) -> ComponentSpec:
    return ComponentSpec(name, f"test:{fmu}", dict(parameters), step_multiple)


def scenario(components, connections=(), outputs=(), interval=None, events=(), **experiment) -> Scenario:
    return Scenario(
        name="test",
        components=list(components),
        connections=list(connections),
        experiment=Experiment(**experiment),
        outputs=OutputSpec([ref(o) for o in outputs], interval),
        events=list(events),
    )


def resolver_for(fmus: dict[str, Path]):
    """An ``fmu_resolver`` mapping ``"test:Name"`` to the built test FMU."""
    def resolve(spec: str, scenario_dir):
        return fmus[spec.split(":", 1)[1]]
    return resolve


class Backend:
    """Runs the master on the built test FMUs (``"fmu"``) or on the pure-Python fakes (``"fake"``)."""

    def __init__(self, kind: str, fmus: dict[str, Path], factory=None) -> None:
        self.kind = kind
        self.fmus = fmus
        self.factory = factory

    def system(self, sc: Scenario, **kw):
        from cosim.system import resolve_system

        return resolve_system(sc, resolver_for(self.fmus), **kw)

    def execution(self, sc: Scenario, observers=(), **kw):
        from cosim.execution import Execution

        factory = kw.pop("factory", self.factory)
        return Execution(self.system(sc), observers, simulator_factory=factory, **kw)

    def run(self, sc: Scenario):
        with self.execution(sc) as ex:
            return ex.run()


def make_backend(kind: str, tmp_path_factory) -> Backend:
    if kind == "fake":
        from fmu_sources.fake import fake_factory, fake_fmus

        return Backend("fake", fake_fmus(tmp_path_factory.mktemp("fake_fmus")), fake_factory())
    return Backend("fmu", get_fmus(tmp_path_factory.mktemp("master_fmus")))
