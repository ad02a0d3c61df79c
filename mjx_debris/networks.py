"""Actor mu(s) and critics Q(s, a) of the TD3 agent (paper Section III and IV.C), as flax modules.

Layers are named `hidden_0, hidden_1, ..., out` so that their parameters can be addressed by name.
A twin pair of critics (Q_1, Q_2 of eq. (24), Q_c1, Q_c2 / Q_o1, Q_o2 of eq. (40)) keeps its parameters
stacked with a leading axis of 2: one `vmap` evaluates both, and the pair is one pytree for the optimizer.
Paper sizes: actor (800, 800); capture critics (400, 400); obstacle critics (600, 600).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class Actor(nn.Module):
    """Deterministic policy mu(s | theta) of eqs. (25)-(26) and (41): ReLU MLP, tanh output in [-1, 1]^action_dim."""

    hidden: Sequence[int]
    action_dim: int

    @nn.compact
    def __call__(self, obs: jnp.ndarray, pre_tanh: bool = False) -> jnp.ndarray:
        """mu(s); with pre_tanh, the output layer's value z before the tanh (mu(s) = tanh(z))."""
        x = obs
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"hidden_{i}")(x))
        z = nn.Dense(self.action_dim, name="out")(x)
        return z if pre_tanh else jnp.tanh(z)


class Critic(nn.Module):
    """State-action value Q(s, a | phi) of eqs. (23)-(24) and (39)-(40): ReLU MLP on concat(s, a), scalar output."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
        x = jnp.concatenate([obs, action], axis=-1)
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"hidden_{i}")(x))
        return nn.Dense(1, name="out")(x)[..., 0]


def init_twin(critic: Critic, key: jax.Array, obs: jnp.ndarray, action: jnp.ndarray):
    """Parameters phi_1, phi_2 of a twin critic pair (eqs. (23)-(24), (39)-(40)), stacked on a leading axis of 2."""
    return jax.vmap(lambda k: critic.init(k, obs, action))(jax.random.split(key, 2))


def apply_twin(critic: Critic, params, obs: jnp.ndarray, action: jnp.ndarray) -> jnp.ndarray:
    """Q_k(s, a | phi_k) for k = 1, 2 (eqs. (23)-(24), (39)-(40)): shape (2, *batch)."""
    return jax.vmap(lambda p: critic.apply(p, obs, action))(params)
