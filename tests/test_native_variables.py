"""The generated C variable tables of the native FMUs equal the Python FMUs' specs."""

import pytest

from fmus import native_variables


@pytest.mark.parametrize("name", sorted(native_variables.FMUS))
def test_generated_header_is_current(name):
    path = native_variables.header_path(name)
    assert path.read_text() == native_variables.header(name), f"run python -m fmus.native_variables ({path})"


def test_header_orders_value_references_as_the_specs():
    text = native_variables.header("RailExcitation")
    specs = native_variables._specs("RailExcitation")
    positions = [text.index(f"EC_RAIL_EXCITATION_{spec.name} = {vr},") for vr, spec in enumerate(specs)]
    assert positions == sorted(positions)
