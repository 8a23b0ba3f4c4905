"""A chain is a system like any assembly: `Chain.system()`, the path system that the
chain's direct solve, audit refinement and dense adjoint read (issue 20, one direct
assembler)."""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest
from chains import boundary, random_chain, stiff_chain

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.solvers.assembly_direct import solve_assembly_direct
from vibropower.systems.system import dof_fields, path_system

W = np.linspace(10.0, 1000.0, 7)
KINDS = [["mobility", "series", "impedance"], ["impedance", "mobility", "series"],
         ["series", "mobility", "mobility"]]


@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("kinds", KINDS)
def test_the_chain_system_is_the_assembly_system(case, kinds):
    """`Chain.system()` has the nodes, loads and prescribed velocities of
    `Chain.to_assembly().system()`, and the direct solve of either gives the other's
    forces and velocities."""
    rng = np.random.default_rng(case)
    chain = random_chain(rng, W, [2, 3, 1, 2], kinds)
    bc = boundary(rng, chain, case)
    mine = chain.system(**bc)
    theirs = chain.to_assembly(**bc).system()
    assert mine.offsets == theirs.offsets and mine.n_dofs == theirs.n_dofs

    def loads(system):
        out = {}
        for node in system.nodes:
            key = tuple(sorted(node.dofs))
            out[key] = (node.force, node.velocity)
        return out

    a, b = loads(mine), loads(theirs)
    assert a.keys() == b.keys()
    for key, (f, v) in a.items():
        g, u = b[key]
        for x, y in ((f, g), (v, u)):
            # the builder leaves an all-zero force out; the path system keeps the zeros
            if x is None or y is None:
                assert (x is None or not np.any(x)) and (y is None or not np.any(y))
            else:
                np.testing.assert_array_equal(x, y)
    f1, v1, _ = solve_assembly_direct(mine)
    res = chain.solve(**bc, method="direct", check=False)
    F, V = [], []
    for k, (s, off) in enumerate(zip(mine.parts, mine.offsets, strict=True)):
        F.append(f1[:, off : off + s.n_in])
        V.append(v1[:, off : off + s.n_in])
        if k == len(mine.parts) - 1:
            F.append(-f1[:, off + s.n_in : off + s.n_terminals])
            V.append(v1[:, off + s.n_in : off + s.n_terminals])
    for k in range(len(F)):
        np.testing.assert_array_equal(res.interface_forces[k], F[k])
        np.testing.assert_array_equal(res.interface_velocities[k], V[k])
    asm = chain.to_assembly(**bc).solve(method="direct", check=False)
    for k, s in enumerate(chain.substructures):
        name = asm.names[k]
        p = asm.power(f"{name}.{s.dofs[0]}") if s.n_in else None
        if p is not None:
            share = 0.5 * np.real(np.conj(res.interface_forces[k][:, 0])
                                  * res.interface_velocities[k][:, 0])
            np.testing.assert_allclose(p, share, rtol=1e-10, atol=1e-12 * np.abs(share).max())


def test_a_stiff_rigid_two_port_is_exact_in_an_assembly_too():
    """The one assembler writes a rigid two-port mass as its constraint rows in every
    topology: the stiff chain's exact direct solve (forces of 1e16 N through a 1 kg mass)
    holds for the same parts as an assembly, without a near-singular warning."""
    chain, w = stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w
    asm = chain.to_assembly(velocity_in=1.0, velocity_out=[])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = asm.solve(method="direct")
    name = res.names[0]
    np.testing.assert_allclose(res.power(f"{name}.in1"), exact, rtol=1e-12)
    assert res.check().ok
    # written as its mobility rows instead, the same system is near-singular
    from vibropower.solvers.assembly_direct import assemble_nodes, rigid_parts
    from vibropower.solvers.direct import solve_coo

    system = asm.system()
    assert list(rigid_parts(system)) == [0]
    (rows, cols, vals), b, _ = assemble_nodes(system, stiff={})
    _, rcond = solve_coo(rows, cols, vals, b)
    assert np.all(rcond < 1e-10) and np.all(res.rcond > 1e-3)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["emm", "eim", "direct"])
def test_a_chain_result_over_dofs_is_its_assembly_result(case, method):
    """`Result.as_assembly_result()` reads the chain's solution as the assembly result of
    its system: every DOF's force, velocity and power, each part's power and the input
    power equal those of solving `Chain.to_assembly()` (1e-9), and its interface powers
    sum to the chain's `P_k - P_(k+1)`."""
    rng = np.random.default_rng(10 + case)
    chain = random_chain(rng, W, [2, 3, 1, 2], KINDS[case % 3])
    bc = boundary(rng, chain, case)
    res = chain.solve(**bc, method=method)
    mine = res.as_assembly_result()
    theirs = chain.to_assembly(**bc).solve()
    assert mine.dofs == theirs.dofs and mine.method == method
    scale = np.max(np.abs(theirs.dof_powers()))
    for a, b in ((mine.forces, theirs.forces), (mine.velocities, theirs.velocities)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))
    np.testing.assert_allclose(mine.dof_powers(), theirs.dof_powers(), atol=1e-9 * scale)
    np.testing.assert_allclose(mine.powers(), theirs.powers(), atol=1e-9 * scale)
    np.testing.assert_allclose(mine.input_power(), theirs.input_power(), atol=1e-9 * scale)
    for k, name in enumerate(res.names, start=1):
        np.testing.assert_allclose(mine.power_into(name), res.power_into(k),
                                   atol=1e-12 * scale)
    np.testing.assert_allclose(mine.input_power(), res.power(1) - res.power(len(res.names) + 1),
                               atol=1e-12 * scale)
    assert mine.check().ok
    # the chain's own DOF accessors are this view's
    ref = f"{res.names[1]}.{chain.substructures[1].dofs[-1]}"
    np.testing.assert_array_equal(res.force(ref), mine.force(ref))
    np.testing.assert_array_equal(res.velocity(ref), mine.velocity(ref))


def test_a_keep_power_chain_result_has_no_dof_view():
    rng = np.random.default_rng(3)
    chain = random_chain(rng, W, [2, 2, 2], ["mobility", "mobility"])
    res = chain.solve(**boundary(rng, chain, 1), keep="power")
    with pytest.raises(vp.InputError, match="keep='power'"):
        res.as_assembly_result()


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_a_chain_result_and_its_assembly_result_answer_the_one_vocabulary_alike(case):
    """One vocabulary over DOFs and parts: every ``force(ref)``, ``velocity(ref)``,
    ``power(ref)`` and ``power_into(name)`` of a chain's result equals its assembly's
    (``Chain.to_assembly().solve()``, 1e-9), ``input_power()`` too, and both say which
    backend ran and pass their audits."""
    rng = np.random.default_rng(30 + case)
    chain = random_chain(rng, W, [2, 1, 3, 2], KINDS[(case + 1) % 3])
    bc = boundary(rng, chain, case)
    a, b = chain.solve(**bc), chain.to_assembly(**bc).solve()
    scale = np.max(np.abs(b.dof_powers()))
    for sub in chain.substructures:
        for dof in sub.dofs:
            ref = f"{sub.name}.{dof}"
            for what in ("force", "velocity"):
                x, y = getattr(a, what)(ref), getattr(b, what)(ref)
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9 * np.max(np.abs(y)))
            np.testing.assert_allclose(a.power(ref), b.power(ref), atol=1e-9 * scale)
        np.testing.assert_allclose(a.power_into(sub.name), b.power_into(sub.name),
                                   atol=1e-9 * scale)
    # input_power is every source's on both: P_1 - P_(n+1) on the chain
    np.testing.assert_allclose(a.input_power(), b.input_power(), atol=1e-9 * scale)
    np.testing.assert_allclose(a.input_power(), a.power(1) - a.power(len(chain.substructures) + 1),
                               atol=1e-15 * scale)
    # the chain's result is the one result type: the assembly's accessors over DOFs
    assert isinstance(a, vp.AssemblyResult) and a.is_chain and not b.is_chain
    assert a.dofs == b.dofs and a.names == b.names
    np.testing.assert_allclose(a.dof_forces, b.forces, rtol=1e-9,
                               atol=1e-9 * np.abs(b.forces).max())
    np.testing.assert_allclose(a.dof_powers(), b.dof_powers(), atol=1e-9 * scale)
    np.testing.assert_allclose(a.power_through(), b.power_through(), atol=1e-9 * scale)
    sa, sb = a.source_powers(), b.source_powers()
    assert sa.keys() == sb.keys()
    for key in sa:
        np.testing.assert_allclose(sa[key], sb[key], atol=1e-9 * scale)
    for name in a.names:
        assert a.part_slice(name) == b.part_slice(name)
    assert a.backend in ("numpy", "numba") and b.backend in ("numpy", "numba")
    assert a.check().ok and b.check().ok
    assert len(repr(a)) < 200 and len(repr(b)) < 200


def test_a_chain_results_forces_are_spelt_interface_forces_and_the_old_spelling_warns():
    """`forces` means the (nf, N) array over DOFs on every result: a chain's tuple per
    interface is `interface_forces`; `res.forces` still gives it, with a warning that
    names the new spelling."""
    rng = np.random.default_rng(2)
    chain = random_chain(rng, W, [2, 1, 2], ["mobility", "impedance"])
    res = chain.solve(**boundary(rng, chain, 1))
    for old, new in (("forces", "interface_forces"), ("velocities", "interface_velocities")):
        with pytest.warns(DeprecationWarning, match=new):
            got = getattr(res, old)
        assert got is getattr(res, new) and len(got) == len(chain.substructures) + 1
    assert res.dof_forces.shape == (W.size, res.system.n_dofs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the library itself reads the new spelling
        res.check(), res.as_assembly_result(), res.to_dataframe("interfaces")


@pytest.mark.parametrize("case", [1, 4])
def test_the_assembly_audit_reads_a_chains_result_as_it_reads_its_dof_view(case):
    """Code written over DOFs takes a chain's result as it is: the assembly audit of the
    chain's result equals its audit of the plain `as_assembly_result()`, residual for
    residual, and passes."""
    from vibropower.audit.assembly_checks import check_assembly

    rng = np.random.default_rng(50 + case)
    chain = random_chain(rng, W, [2, 3, 2], ["mobility", "impedance"])
    res = chain.solve(**boundary(rng, chain, case))
    a, b = check_assembly(res, 1e-6, 1e-12), check_assembly(res.as_assembly_result(), 1e-6,
                                                            1e-12)
    assert a.ok and b.ok and a.messages == b.messages
    np.testing.assert_array_equal(a.balance_residual, b.balance_residual)
    np.testing.assert_array_equal(a.absorbed, b.absorbed)


def test_a_chain_with_repeated_names_reads_over_dofs_as_its_assembly_names_them():
    """Two springs named "k": the view names them "k" and "k#2", as `to_assembly` does,
    and each answers for itself (the second "k" does not shadow the first)."""
    w = np.linspace(10.0, 1000.0, 4)
    chain = vp.Chain([vp.Spring(1e4, 0.1, ports=2, name="k"), vp.Mass(2.0, ports=2, name="m"),
                      vp.Spring(3e4, 0.3, ports=2, name="k")], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=0.0)
    mine = res.as_assembly_result()
    theirs = chain.to_assembly(force_in=1.0, velocity_out=0.0).solve()
    assert mine.names == theirs.names == ("k", "m", "k#2")
    np.testing.assert_allclose(mine.power_into("k"), res.power_into(1), rtol=1e-12)
    np.testing.assert_allclose(mine.power_into("k#2"), res.power_into(3), rtol=1e-12)
    np.testing.assert_allclose(mine.power_into("k"), theirs.power_into("k"), rtol=1e-9)
    # and the chain's result answers to the names its own dofs use
    assert res.dofs == mine.dofs
    for name in ("k", "k#2", "m"):
        np.testing.assert_array_equal(res.power_into(name), mine.power_into(name))
        ref = f"{name}.in1"
        np.testing.assert_array_equal(res.force(ref), mine.force(ref))
        assert res.part_slice(name) == mine.part_slice(name)
    np.testing.assert_allclose(vu.power_into_std(res, "k#2", tolerances={}),
                               np.zeros(w.size))  # resolved, no spread without tolerances


def test_a_dotted_chain_name_is_read_as_its_system_spells_it():
    w = np.linspace(10.0, 1000.0, 4)
    chain = vp.Chain([vp.Mass(2.0, ports=2, name="a.b"), vp.Spring(1e4, 0.1, ports=1,
                                                                   name="k")], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=[])
    assert res.dofs[0] == "a_b.in1" and res.names[0] == "a.b"
    np.testing.assert_array_equal(res.power_into("a_b"), res.power_into("a.b"))
    np.testing.assert_array_equal(res.velocity("a_b.in1"), res.velocity(1)[:, 0])


def test_code_over_parts_takes_a_chains_result_keep_power_too():
    """part_powers() is each part's net power on every result (a chain's powers() is its
    deprecated interface powers): the parts' writers and plots give a chain's result what
    they give its assembly's; a keep="power" chain result exports its interfaces."""
    from vibropower.app.plotting import absorbing_parts
    from vibropower.io.output import parts_power_csv_writer

    w = np.linspace(10.0, 1000.0, 5)
    chain = vp.Chain([vp.Mass(2.0, ports=2, name="m"), vp.Spring(1e4, 0.1, ports=2, name="k"),
                      vp.Mass(1.0, ports=2, name="m2")], omega=w)
    bc = {"force_in": 1.0, "force_out": 0.0}
    res, asm = chain.solve(**bc), chain.to_assembly(**bc).solve()
    np.testing.assert_allclose(res.part_powers(), asm.powers(), rtol=1e-9,
                               atol=1e-15 * np.abs(asm.powers()).max())
    assert absorbing_parts(res) == absorbing_parts(asm) == ["k"]
    buf_a, buf_b = io.BytesIO(), io.BytesIO()
    parts_power_csv_writer(res)(buf_a)
    parts_power_csv_writer(asm)(buf_b)
    assert buf_a.getvalue().splitlines()[0] == buf_b.getvalue().splitlines()[0]
    low = chain.solve(**bc, keep="power")
    np.testing.assert_allclose(low.part_powers(), res.part_powers(), rtol=1e-9,
                               atol=1e-15 * np.abs(asm.powers()).max())
    assert low.to_dataframe().shape == (w.size, 5)  # frequency_Hz and P1..P4
    with pytest.raises(vp.InputError, match="keep='power'"):
        low.source_powers()


def test_dof_fields_reads_strided_interface_blocks_column_by_column():
    """Blocks that are strided views of one array (every other column) are not the
    kernel's contiguous stack: each block's own columns are read."""
    rng = np.random.default_rng(5)
    chain = random_chain(rng, W, [2, 1, 1], ["mobility", "mobility"])
    subs = chain.substructures
    base = rng.normal(size=(W.size, 4)) + 1j * rng.normal(size=(W.size, 4))
    # F_2 and F_3 start where a contiguous stack's would: only the strides tell
    F = [base[:, 0::2], base[:, 2:3], base[:, 3:4]]
    system = path_system(W, subs, "force", F[0], "velocity", F[-1])
    f, v = dof_fields(system, F, [x.copy() for x in F])
    np.testing.assert_array_equal(f[:, :2], F[0])  # S_1's inputs: F_1, columns 0 and 2
    np.testing.assert_array_equal(v[:, :2], F[0])
    np.testing.assert_array_equal(f[:, 2:3], -F[1])  # S_1's output: -F_2
