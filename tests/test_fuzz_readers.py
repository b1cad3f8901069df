"""Fuzz tests (hypothesis) of the dataset CSV reader and the YAML model reader (issue 14).

The only allowed outcomes are a result or :class:`kincal.errors.InputError`: never another
exception (``_csv.Error``, ``RecursionError``, ``TypeError``, ...). The inputs are mutations of
valid files (so most of them get past the first checks) and raw text from an alphabet rich in
the characters that break readers (CR, LF, quotes, commas, NUL, BOM, colons, brackets). Each
test is bounded: ``max_examples`` and no deadline, a few seconds in all.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kincal.dataset import Dataset, DatasetWarning, dataset_to_csv_text, read_csv
from kincal.errors import InputError
from kincal.io.model_file import dumps_robot, loads_robot
from kincal.model import Robot
from kincal.robots import aria

ROBOT = aria()
_rng = np.random.default_rng(14)
_Q = _rng.uniform(ROBOT.limits[:, 0] * 0.5, ROBOT.limits[:, 1] * 0.5, size=(4, ROBOT.n_joints))
CSV_TEXT = dataset_to_csv_text(Dataset.simulate(ROBOT, _Q), ROBOT)
YAML_TEXT = dumps_robot(ROBOT)

NASTY = st.sampled_from(
    ["\r", "\n", "\r\n", '"', ",", "\x00", "\ufeff", ":", "[", "]", "{", "}", "&a", "*a", "!!",
     "0x1A", "0410", "1:30", "yes", "on", "- ", "  ", "#", "'", "e", "-", ".", "1e-3", "~", "?"]
)  # fmt: skip
TEXT = st.lists(st.one_of(st.characters(codec="utf-8"), NASTY), max_size=30).map("".join)


@st.composite
def mutated(draw: st.DrawFn, base: str) -> str:
    """``base`` with a few splices: a span replaced by fuzz, repeated, or cut."""
    text = base
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 40)))
        kind = draw(st.sampled_from(["replace", "repeat", "cut"]))
        if kind == "replace":
            text = text[:i] + draw(TEXT) + text[j:]
        elif kind == "repeat":
            text = text[:i] + text[i:j] * draw(st.integers(2, 200)) + text[j:]
        else:
            text = text[:i] + text[j:]
    return text


def _read_csv_bytes(data: bytes) -> Dataset | None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "data.csv"
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DatasetWarning)
                return read_csv(path, ROBOT)
        except InputError:
            return None


FUZZ = settings(
    max_examples=150, deadline=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)  # fmt: skip


@FUZZ
@given(mutated(CSV_TEXT), st.sampled_from(["\n", "\r\n", "\r"]))
def test_csv_reader_gives_a_dataset_or_an_input_error(text: str, ending: str) -> None:
    """A mutated dataset CSV, in any line-ending form, reads or raises InputError, nothing else."""
    ds = _read_csv_bytes(text.replace("\n", ending).encode("utf-8", "surrogatepass"))
    if ds is not None:
        assert np.all(np.isfinite(ds.q)) and np.all(np.isfinite(ds.T))


@FUZZ
@given(st.binary(max_size=300))
def test_csv_reader_on_random_bytes(data: bytes) -> None:
    """Random bytes (not UTF-8, NUL, BOM, ...) read or raise InputError, nothing else."""
    _read_csv_bytes(data)


def _load(text: str) -> Robot | None:
    try:
        return loads_robot(text)
    except InputError:
        return None


@FUZZ
@given(mutated(YAML_TEXT))
def test_model_reader_gives_a_robot_or_an_input_error(text: str) -> None:
    """A mutated model file loads or raises InputError; a loaded robot has finite parameters."""
    robot = _load(text)
    if robot is not None:
        assert all(math.isfinite(v) for v in robot.parameters)


@FUZZ
@given(TEXT)
def test_model_reader_on_random_text(text: str) -> None:
    """Random short text loads or raises InputError (mostly the latter), nothing else."""
    _load(text)


@FUZZ
@given(st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), TEXT),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.one_of(TEXT, st.integers()), inner, max_size=4)),
    max_leaves=20,
))  # fmt: skip
def test_model_reader_on_random_metadata(meta: object) -> None:
    """Any metadata PyYAML can write, appended to a valid model, loads or raises InputError."""
    import yaml

    try:
        extra = yaml.safe_dump({"metadata": meta})
    except yaml.YAMLError:
        return
    _load(YAML_TEXT + extra)
