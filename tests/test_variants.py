"""Design sweeps: batched, chunked and on a Dask cluster, all equal to one-by-one solves."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower.studies.variants import stack_chains, sweep

OMEGA = np.linspace(5.0, 300.0, 40)


def build(stiffness):
    """Isolators (with mass) on a clamped beam; the isolator stiffness varies."""
    return [
        vp.IsolatorSet(stiffness, 0.2, mass=2.0, count=2, name="mounts"),
        vp.Beam("clamped-clamped", length=3.0, mass=200.0, omega1=60.0, n_modes=8,
                loss_factor=0.05, inputs=[1.0, 2.0], outputs=[], name="base"),
    ]


VARIANTS = [1e5, 3e5, 1e6, 3e6, 1e7]
BC = {"force_in": [1.0, 0.5], "velocity_out": 0}


def one_by_one():
    return np.stack([vp.Chain(build(k), omega=OMEGA).solve(**BC).interface_powers()
                     for k in VARIANTS])


@pytest.mark.parametrize("batch, chunk", [(None, None), (2, None), (2, 7), (1, 13)])
def test_sweep_matches_one_by_one(batch, chunk):
    ref = one_by_one()
    out = sweep(build, VARIANTS, OMEGA, **BC, batch_size=batch, frequency_chunk=chunk,
                progress=False)
    assert out.powers.shape == ref.shape
    assert np.allclose(out.powers, ref, rtol=1e-10, atol=1e-14 * np.abs(ref).max())
    assert np.allclose(out.input_power, ref[:, :, 0], rtol=1e-10)


def test_reduce_and_progress_bar():
    out = sweep(build, VARIANTS[:2], OMEGA, **BC, batch_size=1, progress=True,
                reduce=lambda res: res.velocity(2))
    assert len(out.values) == 2 and out.values[0].shape == (OMEGA.size, 2)
    ref = vp.Chain(build(VARIANTS[1]), omega=OMEGA).solve(**BC)
    assert np.allclose(out.values[1], ref.velocity(2), rtol=1e-10)


def test_stacking_refuses_different_topologies():
    a = [m.substructure(OMEGA) for m in build(1e5)]
    b = [a[0], a[0]]
    with pytest.raises(vp.InputError):
        stack_chains([a, b])


def test_sweep_on_a_dask_cluster():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            out = sweep(build, VARIANTS, OMEGA, **BC, batch_size=2, frequency_chunk=16,
                        client=client, progress=False)
    local = sweep(build, VARIANTS, OMEGA, **BC, batch_size=2, frequency_chunk=16,
                  progress=False)
    np.testing.assert_array_equal(out.powers, local.powers)
    assert np.allclose(out.powers, one_by_one(), rtol=1e-10, atol=1e-14)


def test_chain_powers_streams_chunks():
    from chains import boundary, random_chain

    from vibropower.studies.variants import chain_powers

    rng = np.random.default_rng(4)
    chain = random_chain(rng, OMEGA, [2, 3, 3, 2], ["mobility", "series", "impedance"])
    for case in (1, 3):
        bc = boundary(rng, chain, case)
        ref = chain.solve(**bc, method="direct").interface_powers()
        got = chain_powers(chain, **bc, chunk_size=7)
        assert np.allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    # a prescribed end force on a chain with no impedance (EIM does not apply): direct
    msd = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4), vp.Damper(30.0)], omega=OMEGA)
    got = chain_powers(msd, force_in=1.0, force_out=0)
    assert got.flags.writeable  # as before: the caller's array
    ref = msd.solve(force_in=1.0, force_out=0).interface_powers()
    assert np.allclose(got, ref, rtol=1e-12, atol=1e-15 * np.abs(ref).max())


# -- assemblies -----------------------------------------------------------------------
def build_assembly(stiffness):
    """A machine on two mounts on a beam with a grounded fender: a tree; mounts vary."""
    asm = vp.Assembly(OMEGA)
    asm.add(vp.RigidBody(mass=300.0, inertia=vp.inertia_tensor(30, 40, 30), name="pump",
                         inputs=[vp.Terminal((0.1, 0, 0.2), "z", "drive")],
                         outputs=[vp.Terminal((-0.5, 0, 0), "z", "foot1"),
                                  vp.Terminal((0.5, 0, 0), "z", "foot2")]))
    asm.add(vp.IsolatorSet(stiffness=stiffness, loss_factor=0.2, count=2, name="mounts"))
    asm.add(vp.Beam("free-free", length=4.0, mass=500.0, omega1=80.0, n_modes=10,
                    loss_factor=0.03, inputs=[1.0, 3.0, 2.0], name="raft"))
    asm.add(vp.Spring(2e6, 0.1, ports=2, name="fender"))
    asm.join(["pump.foot1", "pump.foot2"], ["mounts.top1", "mounts.top2"])
    asm.join(["mounts.bottom1", "mounts.bottom2"], ["raft.w@1", "raft.w@3"])
    asm.join("raft.w@2", "fender.in1")
    asm.velocity("fender.out1", 0)
    asm.force("pump.drive", 100.0)
    return asm


@pytest.mark.parametrize("batch, chunk", [(None, None), (2, 7)])
def test_an_assembly_sweep_matches_one_by_one(batch, chunk):
    ones = [build_assembly(k).solve() for k in VARIANTS]
    out = sweep(build_assembly, VARIANTS, OMEGA, batch_size=batch, frequency_chunk=chunk,
                progress=False, reduce=lambda res: res.velocity("raft.w@2"))
    assert out.names == ones[0].names and out.powers.shape == (len(VARIANTS), OMEGA.size, 5)
    scale = max(np.abs(r.input_power()).max() for r in ones)
    for v, res in enumerate(ones):
        np.testing.assert_allclose(out.input_power[v], res.input_power(), rtol=1e-10)
        for name in res.names:
            np.testing.assert_allclose(out.power_into(name)[v], res.powers()[
                :, res.names.index(name)], rtol=1e-9, atol=1e-12 * scale)
        got = np.concatenate(out.values[v]) if chunk else out.values[v]
        np.testing.assert_allclose(got, res.velocity("raft.w@2"), rtol=1e-10)
    # softer mounts, less power into the fender at the top of the sweep
    top = out.power_into("fender")[:, -5:].mean(axis=1)
    assert top[0] < top[-1]


def test_an_assembly_sweep_refuses_what_does_not_fit():
    with pytest.raises(vp.InputError, match="its own loads"):
        sweep(build_assembly, VARIANTS[:2], OMEGA, force_in=[1.0], progress=False)
    with pytest.raises(vp.InputError, match="another frequency grid"):
        sweep(build_assembly, VARIANTS[:2], OMEGA[:-1], progress=False)

    def other(k):
        asm = build_assembly(k)
        if k > 2e5:
            asm.force("raft.w@2", 1.0)  # a load the first variant does not have
        return asm

    with pytest.raises(vp.InputError, match="variant 2 differs"):
        sweep(other, VARIANTS[:2], OMEGA, progress=False)
    with pytest.raises(vp.InputError, match="chain sweep"):
        sweep(build, VARIANTS[:1], OMEGA, **BC, progress=False).power_into("base")
