"""Model files: every type builds the core model it names; bad files give clean errors."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from model_runs import MASS_MODEL, data_model, one_error_line, write_model

import vibropower as vp
from vibropower.app.cli import main
from vibropower.io.atomic import atomic_write, atomic_write_all
from vibropower.io.model_file import TYPES, load_model, parse_model

ROOT = Path(__file__).resolve().parents[1]
END = "\n[boundary]\nforce_in = [1.0]\nvelocity_out = [0.0]\n"
SWEEP = "[sweep]\nomega_min = 2.0\nomega_max = 200.0\npoints = 7\n"


def _load(tmp_path: Path, text: str):
    path = tmp_path / "m.toml"
    path.write_text(text)
    return load_model(path)


def _sub(tmp_path: Path, body: str, boundary: str = END):
    spec = _load(tmp_path, SWEEP + "[[substructure]]\n" + body + boundary)
    return spec, spec.chain[0]


W = vp.log_sweep(2.0, 200.0, 7)


def test_mass_spring_damper(tmp_path):
    _, s = _sub(
        tmp_path,
        'type = "mass"\nmass = 3.0\nports = 2\n',
        "\n[boundary]\nforce_in = [1.0]\nforce_out = [0.0]\n",
    )
    assert np.allclose(s.mobility(), vp.Mass(3.0, ports=2).substructure(W).mobility())
    _, s = _sub(tmp_path, 'type = "spring"\nstiffness = 1e4\nloss_factor = 0.1\ndamping = 2.0\n')
    assert s.form == "series"
    assert np.allclose(s.compliance()[:, 0, 0], vp.Spring(1e4, 0.1, 2.0).compliance(W))
    _, s = _sub(
        tmp_path,
        'type = "damper"\ndamping = 5.0\nports = 1\n',
        "\n[boundary]\nforce_in = 1.0\nvelocity_out = []\n",
    )
    assert np.allclose(s.mobility()[:, 0, 0], 1 / 5.0)


def test_isolators_with_and_without_mass(tmp_path):
    _, s = _sub(
        tmp_path,
        'type = "isolators"\nstiffness = [1e5, 2e5]\nloss_factor = 0.2\nmass = 1.5\n',
        "\n[boundary]\nforce_in = [1, 1]\nvelocity_out = 0\n",
    )
    ref = vp.IsolatorSet([1e5, 2e5], 0.2, 1.5).substructure(W)
    assert s.form == "mobility" and np.allclose(s.mobility(), ref.mobility())
    _, s = _sub(
        tmp_path,
        'type = "isolators"\nstiffness = 1e5\ncount = 3\n',
        "\n[boundary]\nforce_in = [1, 1, 1]\nvelocity_out = 0\n",
    )
    assert s.form == "series" and s.n_in == 3


def test_rigid_body_with_full_inertia_and_vector_direction(tmp_path):
    J = [[10.0, -1.0, 0.0], [-1.0, 12.0, 0.0], [0.0, 0.0, 8.0]]
    body = (
        'type = "rigid_body"\nmass = 50.0\n'
        f"inertia = {J}\n"
        "inputs = [{ position = [0.1, 0.2, 0.0], direction = [0.0, 0.0, 1.0] }]\n"
        "outputs = [{ position = [0.5, 0.0, 0.0] }, { position = [0.0, 0.0, 0.0], "
        'direction = "ry" }]\n'
    )
    _, s = _sub(tmp_path, body, "\n[boundary]\nforce_in = [1.0]\nvelocity_out = [0, 0]\n")
    ref = vp.RigidBody(
        50.0,
        np.array(J),
        inputs=[((0.1, 0.2, 0), (0, 0, 1))],
        outputs=[((0.5, 0, 0), "z"), ((0, 0, 0), "ry")],
    ).substructure(W)
    assert np.allclose(s.mobility(), ref.mobility(), rtol=1e-14)


def test_modal_and_beam_with_slope_terminal(tmp_path):
    body = (
        'type = "modal"\nshapes = [[1.0, 0.5], [1.0, -0.8]]\n'
        "natural_frequencies = [0.0, 40.0]\nmodal_masses = [10.0, 5.0]\nn_in = 1\n"
        "damping_ratios = 0.02\nloss_factor = 0.01\n"
    )
    _, s = _sub(tmp_path, body)
    ref = vp.ModalSubstructure(
        [[1.0, 0.5], [1.0, -0.8]], [0.0, 40.0], [10.0, 5.0], 1, 0.02, 0.01
    ).substructure(W)
    assert np.allclose(s.mobility(), ref.mobility())
    body = (
        'type = "beam"\nbc = "cantilever"\nlength = 2.0\nyoungs_modulus = 2.07e11\n'
        "density = 7850.0\narea = 1e-3\nsecond_moment = 1e-7\nn_modes = 8\n"
        'inputs = [{ x = 2.0, kind = "slope" }]\noutputs = [1.0]\nloss_factor = 0.02\n'
    )
    _, s = _sub(tmp_path, body)
    ref = vp.Beam(
        "clamped-free",
        2.0,
        inputs=[(2.0, "slope")],
        outputs=[1.0],
        n_modes=8,
        youngs_modulus=2.07e11,
        density=7850.0,
        area=1e-3,
        second_moment=1e-7,
        loss_factor=0.02,
    ).substructure(W)
    assert np.allclose(s.mobility(), ref.mobility())


def test_sweep_in_hz_linear_and_solve_method(tmp_path):
    text = (
        '[sweep]\nhz_min = 1.0\nhz_max = 10.0\npoints = 4\nspacing = "linear"\n'
        '[solve]\nmethod = "direct"\n'
        '[[substructure]]\ntype = "mass"\nmass = 1.0\n'
        '[boundary]\nvelocity_in = ["0.5-0.25j"]\nvelocity_out = []\n'
    )
    spec = _load(tmp_path, text)
    assert np.allclose(spec.omega, 2 * np.pi * np.linspace(1, 10, 4))
    assert spec.method == "direct" and spec.title == "m.toml"
    res = spec.solve()
    assert res.method == "direct" and res.case == 2
    assert np.allclose(res.velocity(1)[:, 0], 0.5 - 0.25j)


def test_every_type_is_documented():
    doc = (ROOT / "docs" / "model-files.md").read_text()
    for kind, keys in TYPES.items():
        assert f'type = "{kind}"' in doc, kind
        for key in keys:
            assert f"`{key}`" in doc, (kind, key)


def _doc_blocks():
    doc = (ROOT / "docs" / "model-files.md").read_text()
    return [b.split("```")[0] for b in doc.split("```toml\n")[1:]]


def _doc_models():
    return [b for b in _doc_blocks() if "[boundary]" in b and "file =" not in b]


@pytest.mark.parametrize("text", [b for b in _doc_blocks() if "[[join]]" in b])
def test_worked_assembly_examples_in_the_docs_run(tmp_path, text):
    res = _load(tmp_path, text).solve()
    assert np.all(np.isfinite(res.powers()))
    assert np.allclose(res.input_power(), res.powers().sum(axis=1), rtol=1e-9)


@pytest.mark.parametrize("text", _doc_models())
def test_worked_examples_in_the_docs_run(tmp_path, text):
    res = _load(tmp_path, text).solve()
    assert np.all(np.isfinite(res.interface_powers()))
    assert np.all(res.input_power >= -1e-12 * np.abs(res.input_power).max())


def test_group_and_raft_example():
    spec = load_model(ROOT / "examples" / "raft.toml")
    assert spec.chain.interface_sizes == (2, 4, 4, 4, 4, 0)
    from vibropower.studies.raft import solve_raft

    ref = solve_raft()
    assert np.array_equal(spec.solve().interface_powers(), ref.interface_powers())


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[sweep]\nomega_min = 1.0\nomega_max = 2.0\npoints = 3\nhz_min = 1.0\n", "not both"),
        ("[sweep]\nomega_min = 1.0\nomega_max = 2.0\npoints = 2.5\n", "points must be an integer"),
        ('[sweep]\nomega_min = 1.0\nomega_max = 2.0\npoints = 3\nspacing = "lin"\n', "'linear'"),
        ("[[substructure]]\ntype = 'mass'\nmass = 1.0\n" + END, "missing [sweep]"),
        (SWEEP + "[boundary]\nforce_in = 1\nvelocity_out = 0\n", "no [[substructure]]"),
        (SWEEP + "[[substructure]]\nmass = 1.0\n" + END, "missing required key 'type'"),
        (SWEEP + "[[substructure]]\ntype = 'mass'\n" + END, "missing required key 'mass'"),
        (SWEEP + "[[substructure]]\ntype = 'mass'\nmass = true\n" + END, "got a boolean"),
        (SWEEP + "[[substructure]]\ntype = 'group'\npart = []\n" + END, "at least one"),
        (SWEEP + "[[substructure]]\ntype = 'mass'\nmass = 1.0\nports = 3\n" + END, "ports"),
        ("titel = 'x'\n" + SWEEP, "did you mean 'title'"),
        (SWEEP + "[solve]\nmethod = 'emn'\n", "did you mean 'emm'"),
        (
            SWEEP + "[[substructure]]\ntype = 'rigid_body'\nmass = 1.0\ninertia = [1, 2]\n"
            "inputs = [{position = [0, 0, 0]}]\n" + END,
            "inertia must be",
        ),
        (
            SWEEP + "[[substructure]]\ntype = 'rigid_body'\nmass = 1.0\ninertia = [1, 1, 1]\n"
            "inputs = [{positon = [0, 0, 0]}]\n" + END,
            "did you mean 'position'",
        ),
        (
            SWEEP + "[[substructure]]\ntype = 'beam'\nbc = 'free-free'\nlength = 1.0\nmass = 1.0\n"
            "omega1 = 10.0\ninputs = ['a']\n" + END,
            "inputs[0]",
        ),
        (
            SWEEP + "[[substructure]]\ntype = 'beam'\nbc = 'hinged'\nlength = 1.0\nmass = 1.0\n"
            "omega1 = 10.0\ninputs = [0.5]\n" + END,
            "boundary condition",
        ),
        (
            SWEEP + "[[substructure]]\ntype = 'modal'\nshapes = [[1.0], [1.0, 2.0]]\n"
            "natural_frequencies = [1.0]\nmodal_masses = 1.0\nn_in = 1\n" + END,
            "rectangular",
        ),
        (SWEEP + "[[substructure]]\ntype = 'spring'\nstiffness = 0.0\n" + END, "both be zero"),
    ],
)
def test_bad_files_name_the_problem(tmp_path, text, needle):
    with pytest.raises(vp.ModelFileError) as info:
        _load(tmp_path, text)
    assert needle in str(info.value)
    assert str(info.value).startswith("m.toml") or "m.toml" in str(info.value)


def test_npz_pickles_are_refused(tmp_path):
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    np.savez(
        tmp_path / "d.npz", omega=np.array([1.0, 2.0]), matrix=np.array([[1], [2]], dtype=object)
    )
    text = (
        "[[substructure]]\ntype = 'mobility'\nfile = 'd.npz'\nn_in = 1\n"
        "[boundary]\nforce_in = 1\nforce_out = []\n"
    )
    with pytest.raises(vp.ModelFileError, match="d.npz"):
        _load(tmp_path, text)
    with pytest.raises(vp.ModelFileError, match="obj.npy.*allow_pickle=False"):
        _load(tmp_path, text.replace("d.npz", "obj.npy"))
    np.save(tmp_path / "plain.npy", np.ones((2, 1, 1)))
    with pytest.raises(vp.ModelFileError, match="not an .npz archive"):
        _load(tmp_path, text.replace("d.npz", "plain.npy"))


def test_atomic_writes_leave_nothing_on_failure(tmp_path):
    target = tmp_path / "a.csv"
    atomic_write(target, lambda fh: fh.write(b"old"))

    def half(fh):
        fh.write(b"new, partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write_all({tmp_path / "b.csv": lambda fh: fh.write(b"b"), target: half})
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    import os

    umask = os.umask(0o022)
    os.umask(umask)
    new = atomic_write(tmp_path / "n.csv", lambda fh: fh.write(b"x"))
    assert new.stat().st_mode & 0o777 == 0o666 & ~umask
    os.chmod(new, 0o640)
    atomic_write(new, lambda fh: fh.write(b"y"))
    assert new.stat().st_mode & 0o777 == 0o640 and new.read_bytes() == b"y"


# -- fuzz: random and mutated TOML give a model or a ModelFileError, nothing else ----------
SMALL = (
    SWEEP
    + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    + '[[substructure]]\ntype = "isolators"\nstiffness = 1e4\nloss_factor = 0.1\n'
    + '[[substructure]]\ntype = "beam"\nbc = "free-free"\nlength = 2.0\nmass = 5.0\n'
    + "omega1 = 50.0\nn_modes = 4\ninputs = [0.5]\noutputs = [1.5]\n"
    + '[boundary]\nforce_in = [1.0]\nvelocity_out = ["0"]\n'
)
TOKENS = [
    "=",
    "[",
    "]",
    '"',
    "0",
    "-1",
    "1e400",
    "nan",
    "true",
    "{",
    "}",
    ",",
    "\n",
    "x",
    "type",
    "mass",
    "[[substructure]]",
    "[boundary]",
    "inputs",
    "'j'",
    "1.5",
]


def _check_clean(text: str, tmp_path: Path) -> None:
    try:
        parse_model(tomllib.loads(text), tmp_path / "f.toml")
    except tomllib.TOMLDecodeError:
        pass  # load_model turns these into ModelFileError (tested above)
    except vp.ModelFileError as exc:
        assert "f.toml" in str(exc)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(pos=st.integers(0, len(SMALL)), cut=st.integers(0, 8), token=st.sampled_from(TOKENS))
def test_fuzz_mutated_models(tmp_path, pos, cut, token):
    _check_clean(SMALL[:pos] + token + SMALL[pos + cut :], tmp_path)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=st.lists(st.sampled_from(TOKENS), max_size=30).map(" ".join))
def test_fuzz_random_token_soup(tmp_path, text):
    _check_clean(text, tmp_path)


def test_fuzz_through_load_model(tmp_path):
    path = tmp_path / "f.toml"
    for i in range(0, len(SMALL), 7):
        path.write_text(SMALL[:i] + "=" + SMALL[i:])
        try:
            load_model(path)
        except vp.ModelFileError:
            pass


LEAVES = st.one_of(
    st.integers(-3, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.booleans(),
    st.lists(st.floats(-10, 10), max_size=4),
    st.just([]),
    st.just({}),
    st.just({"x": 1.0}),
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _replace(obj, path, value):
    if not path:
        return value
    import copy

    obj = copy.deepcopy(obj)
    cur = obj
    for key in path[:-1]:
        cur = cur[key]
    cur[path[-1]] = value
    return obj


BASE = tomllib.loads(SMALL)
BASE_PATHS = list(_paths(BASE))[1:]


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(i=st.integers(0, len(BASE_PATHS) - 1), value=LEAVES, drop=st.booleans())
@pytest.mark.filterwarnings("ignore::vibropower.NumericalWarning")
def test_fuzz_mutated_values(tmp_path, i, value, drop):
    """Replace (or delete) one value of a valid parsed model: a model or a ModelFileError."""
    path = BASE_PATHS[i]
    data = _replace(BASE, path, value)
    if drop and isinstance(path[-1], str):
        data = _replace(
            BASE, path[:-1], {k: v for k, v in _get(BASE, path[:-1]).items() if k != path[-1]}
        )
    try:
        spec = parse_model(data, tmp_path / "f.toml")
    except vp.ModelFileError as exc:
        assert "f.toml" in str(exc)
        return
    try:
        res = spec.solve()
    except vp.VibropowerError:
        return  # e.g. a singular system: a clean error too
    assert res.interface_powers().shape[0] == spec.omega.size


def _get(obj, path):
    for key in path:
        obj = obj[key]
    return obj


# -- files the reader must refuse cleanly (issue 10) ---------------------------------------
def test_bom_is_named(tmp_path, capsys):
    """A model file saved with a byte-order mark: the error says so (reliability round 2,
    item 10)."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + MASS_MODEL.encode())
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "byte-order mark (BOM)" in one_error_line(capsys)


def test_degenerate_sweep_is_refused(tmp_path, capsys):
    """omega_max equal to omega_min, in log_sweep and in a model file (reliability round 2,
    item 10)."""
    with pytest.raises(vp.InputError, match="omega_max equals omega_min"):
        vp.log_sweep(10.0, 10.0, 5)
    assert vp.log_sweep(10.0, 10.0, 1).tolist() == [10.0]
    text = MASS_MODEL.replace("omega_max = 100.0", "omega_max = 1.0")
    assert main(["run", str(write_model(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    assert "omega_max equals omega_min" in one_error_line(capsys)


@pytest.mark.parametrize("deep", ["x = " + "[" * 5000 + "]" * 5000,
                                  "x = " + "{a = " * 3000 + "1" + "}" * 3000])
def test_deep_nesting_is_a_clean_error(tmp_path, capsys, deep):
    """Arrays or tables nested thousands deep: one clean error line (reliability round 2,
    item 7)."""
    path = write_model(tmp_path, deep + "\n" + MASS_MODEL)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "nested too deeply" in one_error_line(capsys)


def test_fifo_or_directory_is_refused(tmp_path, capsys):
    """A named pipe or a directory where a file should be is refused as what it is
    (reliability round 2, item 11)."""
    import os

    os.mkfifo(tmp_path / "pipe.npz")
    assert main(["run", str(data_model(tmp_path, "pipe.npz")), "--out", str(tmp_path / "o")]) == 2
    assert "FIFO (named pipe), not a regular file" in one_error_line(capsys)
    os.mkfifo(tmp_path / "model.toml")
    assert main(["run", str(tmp_path / "model.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "FIFO" in one_error_line(capsys)
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "a directory, not a regular file" in one_error_line(capsys)
