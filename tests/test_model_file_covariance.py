"""``covariance = "array"`` of a measured part in a model file: the part carries it (its
diagonal the variance), ``vibropower run`` writes the same ``_std`` columns as the
library's, and a bad covariance is one line, exit 2, nothing written."""

from __future__ import annotations

import numpy as np
import pytest
from model_runs import one_error_line
from test_model_file_uncertainty import _data_model

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.app.cli import main
from vibropower.io.model_file import load_model
from vibropower.io.output import read_power_csv


def _shared(Y):
    """A 2 % error shared by every entry (rank one) plus 1 % independent ones."""
    v = np.abs(Y).reshape(Y.shape[0], -1)
    return (0.02**2 * np.einsum("fa,fb->fab", v, v)
            + np.einsum("fa,ab->fab", (0.01 * v) ** 2, np.eye(v.shape[1]))).astype(complex)


def test_a_covariance_array_is_the_parts_and_reaches_the_std_columns(tmp_path):
    path = _data_model(tmp_path, 'covariance = "cov"', cov=_shared)
    spec = load_model(path)
    sub = spec.chain.substructures[0]
    np.testing.assert_allclose(sub.covariance, _shared(sub.matrix), rtol=1e-15)
    np.testing.assert_allclose(sub.variance, np.einsum("faa->fa", _shared(sub.matrix)).real
                               .reshape(sub.matrix.shape), rtol=1e-15)
    res = spec.solve()
    alone = vp.Chain([sub.with_variance(sub.variance), *spec.chain.substructures[1:]],
                     omega=spec.omega).solve(**spec.solve_kw())
    # the shared part of the error matters: not the variance path's numbers
    assert np.max(np.abs(res.power_std(2) / alone.power_std(2) - 1)) > 0.05
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plot"]) == 0
    header, table = read_power_csv(tmp_path / "out" / "power.csv")
    assert header[-3:] == ["P1_W_std", "P2_W_std", "P3_W_std"]
    np.testing.assert_allclose(table[:, -2], vu.power_std(res, 2), rtol=1e-12)


BAD = {
    "not Hermitian": ('covariance = "skew"', "covariance: s1.npz: covariance must be Hermitian"),
    "not positive": ('covariance = "neg"', "covariance must be positive semi-definite"),
    "another shape": ('covariance = "short"', "covariance must be numbers of shape (30, 4, 4)"),
    "with a variance": ('covariance = "cov"\nvariance = "cov"',
                        "give covariance or variance, not both"),
    "with a coherence": ('covariance = "cov"\ncoherence = 0.9\naverages = 3',
                         "give covariance or coherence, not both"),
    "missing": ('covariance = "nothing"', "covariance: data file 's1.npz' holds no array "
                "'nothing'"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_a_bad_covariance_is_one_line_naming_the_key(tmp_path, capsys, kind):
    keys, needle = BAD[kind]

    def skew(Y):
        c = _shared(Y)
        c[:, 0, 1] += 1e-3 * np.abs(c).max()
        return c

    path = _data_model(tmp_path, keys, cov=_shared, skew=skew,
                       neg=lambda Y: -_shared(Y), short=lambda Y: _shared(Y)[:-1])
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "substructure 1 ('frame'): covariance" in line or "give covariance" in line, line
    assert needle in line, line
    assert not (tmp_path / "out").exists()
