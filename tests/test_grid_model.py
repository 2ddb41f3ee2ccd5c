"""The BabyAI grid model: shapes, feasibility labels vs the env, ONNX export parity, planning."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

import parl
from parl.bundle import load_bundle
from parl.envs.babyai import SCHEMA, make
from parl.language import discover_schema
from parl.models.export import export_bundle
from parl.models.grid import GridModel, GridModelConfig
from parl.planning.onnx_model import OnnxModel

CFG = GridModelConfig(
    channels=8,
    feasibility_channels=8,
    feasibility_heads=2,
    encoder_dilations=(1, 2),
    transition_dilations=(1, 2, 1, 1),
    word_dim=8,
    mlp_hidden=8,
)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def observations(setting: str = "key-door", n: int = 4) -> np.ndarray:
    env = make(setting)
    return np.stack([env.reset(seed=s)[0] for s in range(n)]).astype(np.float32)


def test_shapes_and_ranges():
    torch.manual_seed(0)
    model = GridModel(CFG).eval()
    obs = torch.as_tensor(observations(n=3))
    actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:3]))
    with torch.no_grad():
        z = model.encoder(obs)
        p = model.feasibility(z, actions)
        nxt = model.transition(z, actions)
    assert z.shape == (3, *CFG.latent_shape) == (3, 13, 13, 8)
    assert nxt.shape == z.shape
    assert p.shape == (3,) and bool(((p >= 0) & (p <= 1)).all())


QUERIES = [  # feasibility_keys, feasibility_conjunctive, feasibility_reach_gate
    (False, False, False),
    (True, False, False),
    (False, True, False),
    (False, True, True),
]


def query_config(keys: bool, conjunctive: bool, gate: bool) -> GridModelConfig:
    """:data:`CFG` with one of the :data:`QUERIES`."""
    return replace(
        CFG,
        feasibility_keys=keys,
        feasibility_conjunctive=conjunctive,
        feasibility_reach_gate=gate,
    )


@pytest.mark.parametrize("keys,conjunctive,gate", QUERIES)
def test_scoring_many_actions_at_once_equals_scoring_each(keys, conjunctive, gate):
    """Training's batched dense scoring is the exported per-pair head, action by action."""
    torch.manual_seed(0)
    model = GridModel(query_config(keys, conjunctive, gate)).eval()
    with torch.no_grad():
        z = model.encoder(torch.as_tensor(observations(n=3)))
        keys_ = model.feasibility.project(z)
        actions = torch.as_tensor(np.asarray(SCHEMA.token_table))[None].expand(3, -1, -1)
        many = model.feasibility.head_many(keys_, actions)
        each = torch.stack(
            [model.feasibility.head(keys_, actions[:, d]) for d in range(actions.shape[1])], 1
        )
    assert many.shape == (3, len(SCHEMA.actions))
    torch.testing.assert_close(many, each, rtol=0, atol=1e-5)
    assert float(many.std()) > 0  # different actions get different scores
    # the all-actions graph's logits: the same, with the action side shared by all states
    every = model.feasibility.all_logits(z, actions[0])
    torch.testing.assert_close(every, each, rtol=0, atol=1e-5)


def test_encoder_is_local_and_sees_the_whole_grid():
    """A change in one cell changes the latent there most, and reaches far cells too."""
    torch.manual_seed(0)
    model = GridModel(GridModelConfig(channels=8, encoder_dilations=(1, 2, 4, 8), flood_steps=0))
    model.eval()
    obs = torch.as_tensor(observations(n=1))
    other = obs.clone()
    other[0, 6, 6, 1] = (other[0, 6, 6, 1] + 1) % 6
    with torch.no_grad():
        diff = (model.encoder(obs) - model.encoder(other)).abs().sum(-1)[0]
    assert diff[6, 6] == diff.max()
    assert diff[1, 11] > 0


def ideal_gate_inputs(obs: np.ndarray) -> torch.Tensor:
    """``[B, 2, H, W]`` flood inputs: the true passable cells (empty, unlocked doors, the agent)
    and the agent's cell, for gates that read them one to one."""
    kind, state = obs[..., 0], obs[..., 2]
    passable = (kind == 1) | ((kind == 4) & (state != 2)) | (kind == 10)
    return torch.as_tensor(np.stack([passable, kind == 10], axis=1), dtype=torch.float32)


def test_flood_channels_follow_walls_and_doors():
    """With ideal gates (passable cells, the agent's cell) the flood is exactly reachability."""
    from parl.models.grid import Flood
    from parl.training.labels import reachability

    obs = observations("two-corridors", 3)
    h = ideal_gate_inputs(obs)
    flood = Flood(2, 40)
    with torch.no_grad():  # saturated gates: sigmoid(100 h - 50) is 0 or 1
        flood.gates.weight.copy_(100 * torch.eye(2)[:, :, None, None])
        flood.gates.bias.fill_(-50.0)
        out = flood(h).numpy() > 0.5
    for i in range(len(obs)):
        reached, near = reachability(obs[i])
        assert np.array_equal(out[i, 0], reached)
        assert np.array_equal(out[i, 1], near)


def test_the_weakest_link_flood_does_not_fade_along_a_long_open_path():
    """Every walkable cell 0.9 passable: the product flood fades with the path's length, the
    weakest-link flood reads 0.9 at every reachable cell and 0 beyond walls and shut doors."""
    from parl.models.grid import Flood
    from parl.training.labels import reachability

    obs = observations("two-corridors", 3)
    h = ideal_gate_inputs(obs)
    out = {}
    for weakest in (False, True):
        flood = Flood(2, 40, weakest)
        with torch.no_grad():  # passable cells sigmoid(logit(0.9)), the rest sigmoid(-50)
            flood.gates.weight.copy_(
                torch.diag(torch.tensor([50 + np.log(9), 100.0]))[..., None, None]
            )
            flood.gates.bias.copy_(torch.tensor([-50.0, -50.0]))
            out[weakest] = flood(h).numpy()[:, 0]
    for i in range(len(obs)):
        reached, _ = reachability(obs[i])
        far = reached & (obs[i, ..., 0] != 10)
        assert np.allclose(out[True][i][far], 0.9, atol=1e-5)
        assert out[True][i][~reached].max() < 1e-6
        assert out[False][i][far].min() < 0.4  # 0.9 ** 10: the hall is long
        assert np.all(out[False][i][far] <= out[True][i][far] + 1e-6)


@pytest.mark.parametrize(
    "keys,conjunctive,gate,weakest",
    [
        (True, False, False, False),
        (False, False, False, False),
        (False, True, True, False),
        (False, True, True, True),
    ],
)
def test_export_matches_torch_at_any_batch_and_plans(tmp_path, keys, conjunctive, gate, weakest):
    torch.manual_seed(0)
    cfg = replace(
        CFG,
        feasibility_keys=keys,
        feasibility_conjunctive=conjunctive,
        feasibility_reach_gate=gate,
        flood_min=weakest,
    )
    model = GridModel(cfg).eval()
    with torch.no_grad():  # perturb so that no layer is near-identity
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    schema = discover_schema([[a] for a in SCHEMA.actions])
    obs = observations(n=4)
    out = export_bundle(
        tmp_path / "b",
        encoder=model.encoder,
        feasibility=model.feasibility,
        transition=model.transition,
        schema=schema,
        observation_shape=obs.shape[1:],
        example_observations=obs,
        domain="babyai",
    )
    manifest = json.loads((out / "manifest.json").read_text())
    assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
    onnx = OnnxModel(load_bundle(out))
    table = np.asarray(schema.token_table, np.int64)
    for batch in (1, 5):
        o = observations("all-objects", batch)
        a = table[np.arange(batch) * 5 % len(table)]
        with torch.no_grad():
            z = model.encoder(torch.as_tensor(o))
            f = model.feasibility(z, torch.as_tensor(a)).numpy()
            t = model.transition(z, torch.as_tensor(a)).numpy()
        lat = onnx.encode(o, None)
        assert np.abs(lat - z.numpy()).max() < 1e-4
        assert np.abs(onnx.feasibility(lat, a, None) - f).max() < 1e-4
        assert np.abs(onnx.transition(lat, a, None) - t).max() < 1e-4
        with torch.no_grad():
            every = model.feasibility.all_actions(z, torch.as_tensor(table)).numpy()
        assert np.abs(onnx.feasibility_all(lat, None) - every).max() < 1e-4
    assert manifest["format"] == "parl-bundle/2" and "feasibility_all" in manifest["graphs"]
    env = make("key-door")
    obs0, _ = env.reset(seed=5)
    plan = parl.load(out).plan(obs0, env.unwrapped.mission)
    assert plan.stats is not None


def test_per_pair_graph_folds_the_key_projection_exactly():
    """The exported per-pair logits equal projecting every cell first, with and without keys."""
    torch.manual_seed(0)
    for query in QUERIES:
        model = GridModel(query_config(*query)).eval()
        with torch.no_grad():
            z = model.encoder(torch.as_tensor(observations(n=4)))
            actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:4]))
            folded = model.feasibility.logits(z, actions)
            projected = model.feasibility.head(model.feasibility.project(z), actions)
        torch.testing.assert_close(folded, projected, rtol=0, atol=1e-5)
        assert float(folded.std()) > 0


@pytest.mark.parametrize("content", [0, 3])
def test_a_transition_flooding_from_the_previous_reach_ignores_the_start_gate(content):
    """``flood_from_reach``: T's reach grows from the latent's own (never shrinks) and no start
    gate can seed it elsewhere (with a learned start cell, a gate forced open floods every cell)."""
    obs = torch.as_tensor(observations(n=2))
    actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:2]))
    seeded = {}
    for from_reach in (False, True):
        torch.manual_seed(0)
        cfg = replace(CFG, content_channels=content, content_transition=bool(content))
        model = GridModel(replace(cfg, flood_from_reach=from_reach)).eval()
        with torch.no_grad():
            z = model.encoder(obs)
            before = model.transition(z, actions)
            model.transition.flood.gates.bias[1] = 100.0  # the start gate open everywhere
            after = model.transition(z, actions)
        if from_reach:
            assert bool((before[..., -2] >= z[..., -2] - 1e-6).all())
            torch.testing.assert_close(after[..., -2:], before[..., -2:], atol=0, rtol=0)
        seeded[from_reach] = float(after[..., -2].min())
    assert seeded[False] > 0.99 > seeded[True]
    with pytest.raises(ValueError, match="flood_from_reach"):
        GridModelConfig(flood_steps=0, flood_from_reach=True)


def test_an_agent_start_floods_phi_from_the_agents_cell_only():
    """``agent_start``: phi's reach holds the agent's cell whatever the start gate says (forced shut
    or open), so an unseen object cannot seed it."""
    torch.manual_seed(0)
    obs = torch.as_tensor(observations(n=2))
    agent = obs[..., 0] == 10
    model = GridModel(replace(CFG, agent_start=True)).eval()
    with torch.no_grad():
        shut, opened = [], []
        for bias, out in ((-100.0, shut), (100.0, opened)):
            model.encoder.flood.gates.bias[1] = bias
            out.append(model.encoder(obs)[..., -2])
    torch.testing.assert_close(shut[0], opened[0], atol=0, rtol=0)
    assert bool((shut[0][agent] == 1).all())
    with pytest.raises(ValueError, match="agent_start"):
        GridModelConfig(flood_steps=0, agent_start=True)


def test_the_reach_gate_scores_a_cell_out_of_reach_as_unmatched_whatever_its_content():
    """``feasibility_reach_gate``: a cell's gated score is its conjunctive score plus the log of
    its facing channel (floored), so the best cell pools to the same score when every cell can be
    faced and loses at least log(1 / floor) - its lead when it cannot; no gradient reaches the
    flood through the gate."""
    from parl.models.grid import GATE_FLOOR

    torch.manual_seed(0)
    cfg = replace(CFG, feasibility_keys=False, feasibility_conjunctive=True)
    plain = GridModel(cfg).feasibility.eval()
    gated = GridModel(replace(cfg, feasibility_reach_gate=True)).feasibility.eval()
    gated.load_state_dict(plain.state_dict())
    action = torch.as_tensor(np.asarray(SCHEMA.token_table[:1]))
    latent = torch.randn(1, 13 * 13, cfg.channels)
    latent[..., -1] = 1.0  # every cell can be faced
    g, b, m = plain._word_terms(action)
    with torch.no_grad():
        scores = torch.bmm(latent, g.transpose(1, 2))
        torch.testing.assert_close(
            gated._conjoin(scores, b, m, latent), plain._conjoin(scores, b, m, latent)
        )
        x = (scores + b[:, None]).sigmoid().log() * m[:, None]
        per_cell = x.unflatten(-1, (-1, cfg.feasibility_heads)).sum(-2)[0, :, 0]  # head 0
        best = int(per_cell.argmax())
        hidden = latent.clone()
        hidden[0, best, -1] = 0.0  # the best cell out of reach
        pooled = float(gated._conjoin(scores, b, m, hidden)[0, 0])
        runner_up = float(per_cell.topk(2).values[1])
        assert pooled == pytest.approx(runner_up, abs=1e-5)
        assert float(per_cell[best]) + float(np.log(GATE_FLOOR)) < runner_up
    grads = []
    for feas in (plain, gated):  # every cell faced: the gate adds log 1, and with it no gradient
        flood = latent.clone().requires_grad_(True)
        scores = torch.bmm(flood, g.detach().transpose(1, 2))
        feas._conjoin(scores, b.detach(), m, flood).sum().backward()
        grads.append(flood.grad)
    torch.testing.assert_close(grads[0], grads[1])


def test_with_reach_gate_grad_the_gate_passes_a_gradient_to_the_facing_channel():
    """``reach_gate_grad``: the pooled score moves with the facing channel of the cell it pools
    (d score / d face = 1 / (face + floor)), so feasibility labels train the flood's passability;
    without it the gate is detached. The cells are made to differ only in their facing value, so
    that only the gate reads it."""
    from parl.models.grid import GATE_FLOOR

    torch.manual_seed(0)
    cfg = replace(
        CFG, feasibility_keys=False, feasibility_conjunctive=True, feasibility_reach_gate=True
    )
    action = torch.as_tensor(np.asarray(SCHEMA.token_table[:1]))
    base = torch.randn(1, 1, cfg.channels).expand(1, 13 * 13, cfg.channels).clone()
    grads = {}
    for grad in (False, True):
        feas = GridModel(replace(cfg, reach_gate_grad=grad)).feasibility
        torch.manual_seed(1)
        feas.load_state_dict(GridModel(cfg).feasibility.state_dict())
        g, b, m = feas._word_terms(action)
        face = torch.full((1, 13 * 13), 0.01)
        face[0, 7] = 0.5  # the cell that pools: the most reachable of identical cells
        face.requires_grad_(True)
        latent = torch.cat([base[..., :-1].detach(), face[..., None]], -1)
        scores = torch.bmm(base.detach(), g.detach().transpose(1, 2))
        pooled = feas._conjoin(scores, b.detach(), m, latent)  # [1, heads]
        if pooled.requires_grad:
            pooled.sum().backward()
        grads[grad] = torch.zeros_like(face) if face.grad is None else face.grad
    assert float(grads[False].abs().sum()) == 0.0
    heads = cfg.feasibility_heads
    assert float(grads[True][0, 7]) == pytest.approx(heads / (0.5 + GATE_FLOOR), rel=1e-5)
    assert float(grads[True][0, :7].abs().sum()) == 0.0
    with pytest.raises(ValueError, match="reach_gate_grad needs feasibility_reach_gate"):
        replace(CFG, reach_gate_grad=True)


def test_a_conjunctive_query_needs_every_word_to_match_in_the_same_cell():
    """``feasibility_conjunctive``: per cell, the log-product of one match per word, the same
    terms for a word whatever the action; one word matching nowhere caps the pooled score however
    well the others match, and padding words count for nothing."""
    torch.manual_seed(0)
    cfg = replace(CFG, feasibility_keys=False, feasibility_conjunctive=True)
    feas = GridModel(cfg).feasibility.eval()
    ids = {str(a): i for i, a in enumerate(SCHEMA.actions)}
    table = np.asarray(SCHEMA.token_table)
    red_key, red_ball = (
        torch.as_tensor(table[ids[n]])[None] for n in ("(pick-up red key)", "(pick-up red ball)")
    )
    with torch.no_grad():
        g_key, b_key, m_key = feas._word_terms(red_key)
        g_ball, b_ball, _ = feas._word_terms(red_ball)
        heads = cfg.feasibility_heads
        torch.testing.assert_close(g_key[:, : 2 * heads], g_ball[:, : 2 * heads])  # pick-up, red
        assert (
            float((g_key[:, 2 * heads : 3 * heads] - g_ball[:, 2 * heads : 3 * heads]).abs().max())
            > 1e-3
        )
        words = int((red_key != 0).sum())
        assert m_key.sum() == words * heads  # the padding slot is masked out
        # a latent on which the "key" word matches nowhere for head 0: far along minus its gamma
        direction = -g_key[0, 2 * heads]
        latent = 50.0 * direction / direction.norm() + 0.01 * torch.randn(1, 13 * 13, cfg.channels)
        scores = torch.bmm(latent, g_key.transpose(1, 2)) + b_key[:, None]
        key_terms = torch.nn.functional.logsigmoid(scores[..., 2 * heads])  # [1, cells]
        pooled = feas._conjoin(torch.bmm(latent, g_key.transpose(1, 2)), b_key, m_key)
        assert float(key_terms.amax()) < -5
        assert float(pooled[0, 0]) <= float(key_terms.amax()) + 1e-6  # capped by the missing word
        # the same latent scored with an unmasked padding word gives another score
        unmasked = feas._conjoin(
            torch.bmm(latent, g_key.transpose(1, 2)), b_key, torch.ones_like(m_key)
        )
        assert float((unmasked - pooled).abs().max()) > 1e-4


def test_a_conjunctive_query_matches_the_latent_itself():
    with pytest.raises(ValueError, match="feasibility_conjunctive"):
        GridModelConfig(feasibility_conjunctive=True)  # feasibility_keys defaults to true


def test_content_channels_are_the_cells_own_and_gate_the_shared_flood():
    """With content channels phi's first k channels see only their own cell, and phi and T
    flood through one gate module reading them."""
    torch.manual_seed(0)
    model = GridModel(replace(CFG, content_channels=3)).eval()
    assert model.transition.flood is model.encoder.flood
    assert model.encoder.flood.gates.in_channels == 3
    obs = torch.as_tensor(observations(n=1))
    other = obs.clone()
    other[0, 6, 6, 1] = (other[0, 6, 6, 1] + 1) % 6
    with torch.no_grad():
        a, b = model.encoder(obs), model.encoder(other)
        moved = (a - b).abs()
        assert float(moved[0, 6, 6, :3].sum()) > 0  # the changed cell's content
        assert float(moved[..., :3].sum()) == float(moved[0, 6, 6, :3].sum())  # no other's
        assert float(moved[0, 6, 8, 3:-2].sum()) > 0  # context channels do see it
        actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:1]))
        assert model.transition(a, actions).shape == a.shape
    with pytest.raises(ValueError, match="content_channels"):
        GridModelConfig(channels=8, content_channels=7)


def test_a_content_transition_keeps_the_context_and_floods_from_the_new_content():
    torch.manual_seed(0)
    model = GridModel(replace(CFG, content_channels=3, content_transition=True)).eval()
    obs = torch.as_tensor(observations(n=2))
    actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:2]))
    with torch.no_grad():
        z = model.encoder(obs)
        nxt = model.transition(z, actions)
    torch.testing.assert_close(nxt[..., 3:-2], z[..., 3:-2], rtol=0, atol=0)  # context kept
    assert float((nxt[..., :3] - z[..., :3]).abs().sum()) > 0  # content rewritten
    with pytest.raises(ValueError, match="content_transition"):
        GridModelConfig(channels=8, content_transition=True)


EXACT = "donot_use_mm_for_euclid_dist"  # cdist without the matmul shortcut's rounding


def snapping_case() -> tuple[GridModel, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A content-transition model with 3 content channels, every real cell value, three
    all-objects observations and three actions (the snapping tests' inputs)."""
    from parl.envs.babyai.observation import cell_values

    torch.manual_seed(0)
    model = GridModel(replace(CFG, content_channels=3, content_transition=True)).eval()
    cells = torch.as_tensor(cell_values())
    obs = torch.as_tensor(observations("all-objects", 3))
    actions = torch.as_tensor(np.asarray(SCHEMA.token_table[:3]))
    return model, cells, obs, actions


def test_snapping_keeps_real_cells_and_the_context_and_needs_a_content_transition():
    """``snap_content``: the codebook is phi's content of every possible cell; phi's own content,
    already such a row, is kept exactly; T's output moves, its context channels do not; a model
    without the content transition refuses it and stays unsnapped."""
    from parl.models.grid import snap

    model, cells, obs, actions = snapping_case()
    seen = {tuple(v) for v in obs.reshape(-1, 5).long().tolist()}
    assert seen <= {tuple(v) for v in cells.long().tolist()}  # the list covers real scenes
    with torch.no_grad():
        z = model.encoder(obs)
        raw = model.transition(z, actions)
        model.transition.snap_content(model.encoder, cells, 0.5)
        codes = model.transition.codebook
        assert codes is not None and codes.shape == (len(cells), 3)
        kept = snap(z[..., :3].permute(0, 3, 1, 2), codes, 0.5).permute(0, 2, 3, 1)
        snapped = model.transition(z, actions)
    torch.testing.assert_close(kept, z[..., :3], rtol=0, atol=1e-6)
    assert float((raw[..., :3] - snapped[..., :3]).abs().max()) > 1e-3  # it did move T's output
    torch.testing.assert_close(snapped[..., 3:-2], z[..., 3:-2], rtol=0, atol=0)  # context kept
    plain = GridModel(CFG)
    with pytest.raises(ValueError, match="content_transition"):
        plain.transition.snap_content(plain.encoder, cells, 0.5)
    assert plain.transition.codebook is None


def test_a_snapping_margin_snaps_only_the_cells_near_one_real_cell():
    """``snap_content(..., margin)``: a cell closer to its nearest code than ``margin`` times the
    runner-up takes that code, any other keeps T's blend; a margin outside (0, 1) is refused
    (1 would snap every cell, ties included)."""
    model, cells, obs, actions = snapping_case()
    with torch.no_grad():
        z = model.encoder(obs)
        raw = model.transition(z, actions)[..., :3].reshape(-1, 3)
        model.transition.snap_content(model.encoder, cells, margin=0.5)
        codes = model.transition.codebook
        assert codes is not None
        out = model.transition(z, actions)[..., :3].reshape(-1, 3)
    d = torch.cdist(raw, codes, compute_mode=EXACT).topk(2, largest=False)
    sure = d.values[:, 0] < 0.5 * d.values[:, 1]
    assert 0 < int(sure.sum()) < len(sure)  # both kinds of cell occur
    torch.testing.assert_close(out[sure], codes[d.indices[sure, 0]], rtol=0, atol=1e-5)
    torch.testing.assert_close(out[~sure], raw[~sure], rtol=0, atol=1e-6)
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="margin"):
            model.transition.snap_content(model.encoder, cells, margin=bad)
    assert model.transition.margin == 0.5  # a refused margin is not kept


def test_a_recorded_config_drops_retired_options_only_where_they_were_off():
    """``GridModelConfig.from_json``: a config recorded before options were retired loads when
    they were off (and fields added since take their defaults); one with a retired option on, or
    with a key no version had, is refused by name."""
    from parl.models.grid import RETIRED_OPTIONS

    recorded = CFG.to_json()
    del recorded["agent_start"]  # a field added since
    old = {**recorded, **RETIRED_OPTIONS}
    assert GridModelConfig.from_json(old) == CFG
    with pytest.raises(ValueError, match="context_norm = True"):
        GridModelConfig.from_json({**old, "context_norm": True})
    with pytest.raises(ValueError, match="unknown model config keys: chanels"):
        GridModelConfig.from_json({**recorded, "chanels": 8})
