"""Function approximators for the actor and the critics, behind one interface.

Each approximator is a small frozen dataclass (static, so jitted code can close over it):

- ``init(key) -> (params, opt_state)``
- ``apply(params, obs) -> (B, A)``: Q-values for a critic, probabilities for an actor
- ``prepare(obs, action)``: data computed once per batch and shared by every fit on it
- ``fit(params, opt_state, obs, action, targets, active, prepared) -> (params, opt_state)``:
  move the function toward ``targets`` (B, A) on the batch; when ``active`` is False the
  call is an exact no-op.

The tables differ where one operation over all N_c critics, or over their N_c batches, is
faster (``bdpi``). The tabular critic is used only stacked (all N_c tables as one,
``TabularCritic.stacked``), which has, in place of ``fit``, ``entries(params, obs, action)``
(Q(s, a) of each batch entry) and ``fit_entries(params, opt_state, targets, current,
active, prepared)`` (Eq. 1's target of the taken action only), so the critics' update
reads and writes single entries (``bdpi.update_critics``). The tabular actor has, in place
of ``prepare``, ``prepare_stacked(obs)`` for the N_c batches at once
(``bdpi.update_actor``).

Observations are either indices (``Discrete`` spaces: one-hot inputs, computed as row
lookups) or float vectors (1-D ``Box`` spaces, neural backend only).

Tabular fitting writes the target into the table. A state-action pair that appears
several times in one batch receives the mean of its targets (the least-squares solution
of the batch's squared error for that entry); for the actor, a state that appears several
times receives the mean of its target rows. Duplicates of a deterministic transition have
equal targets, so the mean is then the target itself.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax

from . import adam
from .flat import gather_rows, scatter_add_rows


def _stacked_rows(obs: jax.Array, num_states: int) -> jax.Array:
    """Rows of N stacked tables of ``num_states`` rows for a batch per table, obs (N, B)."""
    return obs + num_states * jnp.arange(obs.shape[0], dtype=obs.dtype)[:, None]


def duplicate_weights(keys: jax.Array, size: int) -> jax.Array:
    """1 / (number of batch entries sharing each entry's key): weights that turn a
    scatter-add of (target - current) into a write of the mean target."""
    counts = scatter_add_rows(jnp.zeros(size, jnp.float32), keys, jnp.ones(keys.shape, jnp.float32))
    return 1.0 / gather_rows(counts, keys)


def _write_mean(flat_table: jax.Array, keys: jax.Array, values: jax.Array, weights: jax.Array, active,
                current: jax.Array | None = None) -> jax.Array:
    """Writes ``values`` at ``keys`` of a flat table; keys that repeat get the mean of their
    values. ``current``: ``flat_table[keys]`` when the caller has it. An exact no-op when not
    ``active`` (the indices fall out of range and drop)."""
    delta = (values - (gather_rows(flat_table, keys) if current is None else current)) * weights
    index = jnp.where(active, keys, flat_table.size)
    return scatter_add_rows(flat_table, index, delta)


@dataclasses.dataclass(frozen=True)
class TabularCritic:
    """Q(s, .) as a (num_states, num_actions) table with tiny random initial values; the
    critics' update uses it stacked (``stacked``)."""

    num_states: int
    num_actions: int
    init_scale: float
    init_offset: float = 0.0

    def init(self, key):
        table = jax.random.uniform(
            key, (self.num_states, self.num_actions), jnp.float32, -self.init_scale, self.init_scale
        )
        if self.init_offset:  # no addition at 0: the tables keep their bits (and signed zeros)
            table = table + jnp.float32(self.init_offset)
        return table, ()

    def apply(self, params, obs):
        return gather_rows(params, obs)

    def stacked(self, num_critics: int) -> "StackedTabularCritic":
        return StackedTabularCritic(self, num_critics)


@dataclasses.dataclass(frozen=True)
class StackedTabularCritic:
    """All N_c tabular critics as one approximator: params (N_c, S, A), obs and actions
    (N_c, B). The N_c tables are addressed as one flat table (critic c's entries offset by
    c S A), so each lookup is one gather and each fit one scatter where ``jax.vmap`` over
    the critics made batched ones, which XLA's CPU backend runs about twice as slowly
    (docs/performance.md). Same numbers: the critics' entries never collide."""

    single: TabularCritic
    num_critics: int

    def _rows(self, obs):
        return _stacked_rows(obs, self.single.num_states)

    def apply(self, params, obs):
        return gather_rows(params.reshape(-1, self.single.num_actions), self._rows(obs))

    def prepare(self, obs, action):
        """Per-batch data shared by the N_t fits on the N_c batches: entry keys and duplicate weights."""
        keys = (self._rows(obs) * self.single.num_actions + action).reshape(-1)
        return keys, duplicate_weights(keys, self.num_critics * self.single.num_states * self.single.num_actions)

    def entries(self, params, obs, action):
        """Q(s, a) of each critic's batch (obs, action: (N_c, B)): one scalar lookup each."""
        keys = self._rows(obs) * self.single.num_actions + action
        return gather_rows(params.reshape(-1), keys)

    def fit_entries(self, params, opt_state, targets, current, active, prepared):
        """Writes Eq. 1's targets (N_c, B) at the batch's entries, the mean where an entry
        repeats; ``current``: those entries' values under ``params`` (``entries``)."""
        keys, weights = prepared
        flat = _write_mean(params.reshape(-1), keys, targets.reshape(-1), weights, active, current.reshape(-1))
        return flat.reshape(params.shape), opt_state


@dataclasses.dataclass(frozen=True)
class TabularActor:
    """pi(.|s) as a (num_states, num_actions) table of distributions, uniform at first.

    Each target row is renormalised to a distribution before it is written (the corrected
    target of Eq. 6 is not one)."""

    num_states: int
    num_actions: int

    def init(self, key):
        del key
        return jnp.full((self.num_states, self.num_actions), 1.0 / self.num_actions, jnp.float32), ()

    def apply(self, params, obs):
        return gather_rows(params, obs)

    def prepare_stacked(self, obs):
        """The duplicate weights of N_c batches at once, obs (N_c, B), for their N_c fits:
        one count table of N_c S rows."""
        rows = _stacked_rows(obs, self.num_states).reshape(-1)
        return duplicate_weights(rows, obs.shape[0] * self.num_states).reshape(obs.shape)

    def fit(self, params, opt_state, obs, action, targets, active, prepared):
        del action
        rows = targets / jnp.sum(targets, axis=-1, keepdims=True)
        delta = (rows - gather_rows(params, obs)) * prepared[:, None]
        return scatter_add_rows(params, jnp.where(active, obs, self.num_states), delta), opt_state


def _glorot(key, fan_in: int, fan_out: int) -> jax.Array:
    limit = jnp.sqrt(6.0 / (fan_in + fan_out))
    return jax.random.uniform(key, (fan_in, fan_out), jnp.float32, -limit, limit)


def _torch_uniform(key, shape, fan_in: int) -> jax.Array:
    """PyTorch ``nn.Linear``'s default draw: uniform in +-1/sqrt(fan_in), weights and biases alike."""
    bound = 1.0 / jnp.sqrt(jnp.float32(fan_in))
    return jax.random.uniform(key, shape, jnp.float32, -bound, bound)


def _unique_rows(obs: jax.Array, num_rows: int) -> tuple[jax.Array, jax.Array]:
    """The distinct indices of a batch, padded, and each entry's position among them.

    Returns ``(rows, inverse)``, both (B,) int32: ``rows`` holds the distinct values of
    ``obs`` in increasing order followed by ``num_rows`` (out of range: the fit's scatters
    drop it), and ``rows[inverse] == obs``. A sort of the batch, shared by the fits on it."""
    size = obs.shape[0]
    obs = obs.astype(jnp.int32)
    ordered, order = jax.lax.sort((obs, jnp.arange(size, dtype=jnp.int32)), num_keys=1)
    first = jnp.concatenate([jnp.ones(1, bool), ordered[1:] != ordered[:-1]])
    # an associative scan, not jnp.cumsum: XLA's CPU backend runs cumsum as a reduce-window
    # of the whole length, quadratic in B (the same integers)
    segment = jax.lax.associative_scan(jnp.add, first.astype(jnp.int32)) - 1
    rows = jnp.full(size, num_rows, jnp.int32).at[jnp.where(first, segment, size)].set(ordered, mode="drop")
    inverse = jnp.zeros(size, jnp.int32).at[order].set(segment)
    return rows, inverse


_UNROLLED_OUTPUTS = 16


def _select(active, new, old):
    return jax.tree_util.tree_map(lambda n, o: jnp.where(active, n, o), new, old)


@dataclasses.dataclass(frozen=True)
class NeuralNetwork:
    """The paper's network (section 5.2): one hidden layer of tanh units, one output per
    action, Glorot-uniform weights and zero biases (or PyTorch's default, ``init_scheme``
    "torch"); a softmax output for the actor.

    Index observations are one-hot inputs, computed as a row lookup of the first weight
    matrix (the same numbers as the dense product). Fitting is ``gradient_steps`` Adam
    steps on the mean squared error over the batch and the actions; the Adam state
    (``optax.adam``'s, unchanged in type) persists from one fit to the next.

    With index inputs a fit gives the numbers of dense Adam on the one-hot network (to float
    rounding), in two parts (docs/performance.md, "Neural backend performance"):

    - the distinct batch rows of ``w1`` (at most B, found once per batch by ``prepare``),
      gathered into a block with their Adam moments, and the small parameters (``b1``,
      ``w2``, ``b2``) take the ``gradient_steps`` real Adam steps (``adam.step``, optax's
      formulas), with gradients computed per distinct row (``_row_gradients``);
    - every other row of ``w1`` has an exactly zero gradient at each of those steps, so its
      steps are Adam's zero-gradient recurrence: rows outside the batch still move while
      their first moment is not zero. It is applied to the whole matrix in one fused pass
      (``adam.zero_gradient_steps``), then the block is written back over the batch rows.

    ``active=False`` leaves parameters and optimiser state bit-identical.
    """

    num_inputs: int
    num_actions: int
    hidden_units: int
    learning_rate: float
    adam_eps: float
    gradient_steps: int
    softmax: bool
    index_inputs: bool = True
    init_scheme: str = "glorot"  # BDPIConfig.init
    biases: bool = True  # BDPIConfig.network_biases: False keeps b1 and b2 at 0

    @property
    def optimizer(self):
        return optax.adam(self.learning_rate, eps=self.adam_eps)

    def init(self, key):
        if self.init_scheme == "torch":
            k1, k2, k3, k4 = jax.random.split(key, 4)
            n, h, a = self.num_inputs, self.hidden_units, self.num_actions
            params = {"w1": _torch_uniform(k1, (n, h), n), "b1": _torch_uniform(k2, (h,), n),
                      "w2": _torch_uniform(k3, (h, a), h), "b2": _torch_uniform(k4, (a,), h)}
            if not self.biases:
                params = dict(params, b1=jnp.zeros(h, jnp.float32), b2=jnp.zeros(a, jnp.float32))
            return params, self.optimizer.init(params)
        k1, k2 = jax.random.split(key)
        params = {
            "w1": _glorot(k1, self.num_inputs, self.hidden_units),
            "b1": jnp.zeros(self.hidden_units, jnp.float32),
            "w2": _glorot(k2, self.hidden_units, self.num_actions),
            "b2": jnp.zeros(self.num_actions, jnp.float32),
        }
        return params, self.optimizer.init(params)

    def _head(self, params, pre):
        b1, b2 = params["b1"], params["b2"]
        if not self.biases:  # zero gradients: Adam's moments stay 0, and so do the biases
            b1, b2 = jax.lax.stop_gradient(b1), jax.lax.stop_gradient(b2)
        out = jnp.tanh(pre + b1) @ params["w2"] + b2
        return jax.nn.softmax(out, axis=-1) if self.softmax else out

    def apply(self, params, obs):
        if self.index_inputs:
            pre = params["w1"][obs]  # one-hot(obs) @ w1
        else:
            pre = obs @ params["w1"]
        return self._head(params, pre)

    def prepare(self, obs, action):
        """Index inputs: ``(rows, inverse)`` of the batch's distinct observations."""
        del action
        return _unique_rows(obs, self.num_inputs) if self.index_inputs else ()

    def _adam_steps(self, params, opt_state, loss):
        """``gradient_steps`` optax.adam steps of ``loss`` from ``params``."""
        optimizer = self.optimizer

        def gradient_step(_, carry):
            p, s = carry
            updates, s = optimizer.update(jax.grad(loss)(p), s, p)
            return optax.apply_updates(p, updates), s

        return jax.lax.fori_loop(0, self.gradient_steps, gradient_step, (params, opt_state))

    def _row_gradients(self, block, inverse, targets):
        """Gradients of the batch's mean squared error, per distinct row, transposed.

        ``block`` holds the small parameters and, transposed, ``w1``'s distinct batch rows
        (``w1``: (H, B), padded) and ``w2`` ((A, H)); ``targets`` is (A, B); batch entry i
        is row ``inverse[i]``. Entries that share a row share its hidden layer, so the output
        layer runs once per row and the output gradients of duplicates are summed (an
        (A, B) scatter-add) before they reach the hidden layer; the hidden-layer gradient is
        then the gradient of ``w1``'s rows itself. The derivatives of the dense one-hot
        network, summed in another order. The layout makes every large product a
        row-major matrix product and every large reduction a row sum, which XLA's CPU
        backend runs several times faster than the other orientations
        (docs/performance.md, "Neural backend performance")."""
        h = jnp.tanh(block["w1"] + block["b1"][:, None])  # (H, B)
        out = (block["w2"] @ h)[:, inverse] + block["b2"][:, None]  # (A, B)
        if self.softmax:
            out = jax.nn.softmax(out, axis=0)
        d_out = (2.0 / targets.size) * (out - targets)
        if self.softmax:
            d_out = out * (d_out - jnp.sum(d_out * out, axis=0, keepdims=True))
        d_z = jnp.zeros((self.num_actions, h.shape[1]), d_out.dtype).at[:, inverse].add(d_out)  # (A, B)
        d_w2 = d_z @ jax.lax.optimization_barrier(h.T)  # a materialised transpose: (A, B) @ (B, H)
        if self.num_actions <= _UNROLLED_OUTPUTS:  # (H, A) @ (A, B) as A element-wise terms
            d_h = block["w2"][0][:, None] * d_z[0]
            for a in range(1, self.num_actions):
                d_h = d_h + block["w2"][a][:, None] * d_z[a]
        else:
            d_h = block["w2"].T @ d_z
        d_pre = (d_h + d_h * h) * (1.0 - h)  # tanh' as jax.nn differentiates it
        if not self.biases:  # as _head's stop_gradient: Adam's moments stay 0, and so do the biases
            return {"w1": d_pre, "b1": jnp.zeros_like(block["b1"]), "w2": d_w2, "b2": jnp.zeros_like(block["b2"])}
        return {"w1": d_pre, "b1": jnp.sum(d_pre, axis=1), "w2": d_w2, "b2": jnp.sum(d_out, axis=1)}

    def fit(self, params, opt_state, obs, action, targets, active, prepared):
        del action
        if not self.index_inputs:

            def dense_loss(p):
                return jnp.mean(jnp.square(self.apply(p, obs) - targets))

            return _select(active, self._adam_steps(params, opt_state, dense_loss), (params, opt_state))

        rows, inverse = prepared
        adam_state, rest = opt_state
        count, mu, nu = adam_state.count, adam_state.mu, adam_state.nu

        # The batch rows of w1 (padding reads row num_inputs - 1, never used) and the small
        # parameters take the real Adam steps, in the transposed layout of _row_gradients.
        take = jnp.minimum(rows, self.num_inputs - 1)

        def to_block(tree):
            return dict(tree, w1=tree["w1"].at[take].get(mode="promise_in_bounds").T, w2=tree["w2"].T)

        def from_block(tree):
            return dict(tree, w1=tree["w1"].T, w2=tree["w2"].T)

        targets_t = targets.T

        def gradient_step(_, carry):
            p, m, v, c = carry
            grads = self._row_gradients(p, inverse, targets_t)
            return adam.step(p, m, v, grads, c, self.learning_rate, self.adam_eps)

        block, block_mu, block_nu, block_count = jax.lax.fori_loop(
            0, self.gradient_steps, gradient_step, (to_block(params), to_block(mu), to_block(nu), count)
        )
        block, block_mu, block_nu = from_block(block), from_block(block_mu), from_block(block_nu)

        # Every row of w1 as if its gradient were zero, then the batch rows written back.
        dead = adam.zero_gradient_steps(
            params["w1"], mu["w1"], nu["w1"], count, self.gradient_steps, self.learning_rate, self.adam_eps
        )
        w1, mu_w1, nu_w1 = _select(active, dead, (params["w1"], mu["w1"], nu["w1"]))
        index = jnp.where(active, rows, self.num_inputs)  # padding and inactive writes drop

        def without_w1(tree):
            return {k: v for k, v in tree.items() if k != "w1"}

        small_params, new_count, small_mu, small_nu = _select(
            active,
            (without_w1(block), block_count, without_w1(block_mu), without_w1(block_nu)),
            (without_w1(params), count, without_w1(mu), without_w1(nu)),
        )
        new_params = dict(small_params, w1=w1.at[index].set(block["w1"], mode="drop"))
        new_mu = dict(small_mu, w1=mu_w1.at[index].set(block_mu["w1"], mode="drop"))
        new_nu = dict(small_nu, w1=nu_w1.at[index].set(block_nu["w1"], mode="drop"))
        return new_params, (adam_state._replace(count=new_count, mu=new_mu, nu=new_nu), rest)


def make_approximators(config, num_observations: int, num_actions: int, index_inputs: bool = True):
    """(critic, actor) approximators for a BDPIConfig."""
    if config.backend == "tabular":
        if not index_inputs:
            raise ValueError("the tabular backend needs a Discrete observation space; use backend='neural'")
        return (
            TabularCritic(num_observations, num_actions, config.tabular_init_scale, config.tabular_init_offset),
            TabularActor(num_observations, num_actions),
        )
    common = dict(
        num_inputs=num_observations,
        num_actions=num_actions,
        hidden_units=config.hidden_units,
        learning_rate=config.adam_lr,
        adam_eps=config.adam_eps,
        gradient_steps=config.gradient_steps,
        index_inputs=index_inputs,
        init_scheme=config.init,
        biases=config.network_biases,
    )
    actor = {**common, "learning_rate": config.adam_lr * config.actor_adam_scale}
    return NeuralNetwork(softmax=False, **common), NeuralNetwork(softmax=True, **actor)
