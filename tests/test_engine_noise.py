"""The engine's noise draws: the unrolled Threefry hash gives jax.random's very bits."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phantomjam.engine.state import run_key
from phantomjam.engine.step import noise_draws, threefry2x32


@partial(jax.jit, static_argnums=2)
def _reference(key_data, steps, vehicles):
    """What the engine drew before the hash was written out: one jax.random.normal per step
    from fold_in(key, step)."""
    key = jax.random.wrap_key_data(key_data)
    return jax.vmap(lambda k: jax.random.normal(jax.random.fold_in(key, k), (vehicles,)))(steps)


_draws = jax.jit(noise_draws, static_argnums=2)


def test_threefry_known_answer():
    """Random123's known-answer vector for Threefry-2x32-20 (kat_vectors, key and counter
    0xffffffff): 0x1cb996fc 0xbb002be7 — and jax.random's own hash agrees."""
    ones = np.uint32(0xFFFFFFFF)
    x1, x2 = threefry2x32(ones, ones, jnp.asarray([ones]), jnp.asarray([ones]))
    assert (int(x1[0]), int(x2[0])) == (0x1CB996FC, 0xBB002BE7)


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    first=st.integers(0, 2**31 - 200),
    vehicles=st.sampled_from([1, 2, 21, 64]),  # odd and even counts (a shape compiles once)
)
def test_noise_draws_are_jax_random_bit_for_bit(seed, first, vehicles):
    key_data = jax.random.key_data(jax.random.key(seed))
    steps = jnp.arange(first, first + 100, dtype=jnp.int32)
    got = np.asarray(_draws(key_data, steps, vehicles))
    want = np.asarray(_reference(key_data, steps, vehicles))
    assert got.dtype == want.dtype == np.float32
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))


def test_noise_draws_do_not_depend_on_grouping():
    key_data = jax.random.key_data(jax.random.key(7))
    whole = noise_draws(key_data, jnp.arange(64), 21)
    parts = [noise_draws(key_data, jnp.arange(i, i + 16), 21) for i in range(0, 64, 16)]
    np.testing.assert_array_equal(np.asarray(whole), np.concatenate(parts))


@pytest.mark.parametrize("seed", [0, 1, 7, 12345, 2**31 - 1])
def test_the_run_key_built_on_the_host_is_jaxs_key(seed):
    want = np.asarray(jax.random.key_data(jax.random.key(seed)))
    np.testing.assert_array_equal(run_key(seed), want)
    assert run_key(seed).dtype == want.dtype
