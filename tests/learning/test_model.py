"""The actor-critic network: shapes, parameter count, any view radius, the linear variant."""

import pytest
import torch

from mapper_pbt.config import ModelConfig
from mapper_pbt.learning.model import ActorCritic, count_parameters

#: The authors' network has "about 115k" parameters; ours adds the paper's second shared FC layer
#: (64 x 64 + 64 = 4,160), so we allow 5 %.
AUTHORS_PARAMETERS = 115_000
TOLERANCE = 0.05


def test_default_parameter_count_is_close_to_the_authors():
    count = count_parameters(ActorCritic(ModelConfig()))
    assert count == 118_698  # the exact number for the default config and a 15 x 15 view
    assert abs(count - AUTHORS_PARAMETERS) <= TOLERANCE * AUTHORS_PARAMETERS


def test_one_shared_layer_matches_the_authors_code_within_one_percent():
    count = count_parameters(ActorCritic(ModelConfig(shared_fc=(64,))))
    assert abs(count - AUTHORS_PARAMETERS) <= 0.01 * AUTHORS_PARAMETERS


def test_forward_shapes_and_finite_outputs():
    torch.manual_seed(0)
    model = ActorCritic(ModelConfig())
    logits, value = model(torch.randn(5, 3, 15, 15), torch.randn(5, 3))
    assert logits.shape == (5, 9) and value.shape == (5,)
    assert torch.isfinite(logits).all() and torch.isfinite(value).all()


@pytest.mark.parametrize("radius", [1, 2, 3, 4, 5, 7, 10, 16])
def test_every_view_radius_builds_and_runs(radius):
    side = 2 * radius + 1
    model = ActorCritic(ModelConfig(), image_shape=(3, side, side))
    logits, value = model(torch.randn(2, 3, side, side), torch.randn(2, 3))
    assert logits.shape == (2, 9) and value.shape == (2,)
    assert model.flat_features >= 1


def test_flattened_size_follows_the_pools():
    # 15 -> pool 3 stride 3 -> 5 -> pool 3 stride 2 -> 2; last conv has 32 channels: 32 * 2 * 2.
    assert ActorCritic(ModelConfig()).flat_features == 128
    # 21 -> 7 -> 3
    assert ActorCritic(ModelConfig(), image_shape=(3, 21, 21)).flat_features == 32 * 3 * 3


def test_initial_policy_is_nearly_uniform():
    torch.manual_seed(1)
    logits, _ = ActorCritic(ModelConfig())(torch.randn(64, 3, 15, 15), torch.randn(64, 3))
    probs = torch.softmax(logits, dim=1)
    entropy = -(probs * probs.log()).sum(1)
    assert (entropy > 0.99 * torch.log(torch.tensor(9.0))).all()


def test_linear_variant_has_no_relu_between_convolutions_and_is_linear_in_the_image():
    relu = ActorCritic(ModelConfig())
    linear = ActorCritic(ModelConfig(activation="linear"))
    assert sum(isinstance(m, torch.nn.ReLU) for m in relu.conv) == 6
    assert not any(isinstance(m, torch.nn.ReLU) for m in linear.conv)
    # Without nonlinearity or pooling the conv stack is exactly linear: f(2x) - 2 f(x) = -f(0) (biases).
    unpooled = ActorCritic(ModelConfig(activation="linear", pool_after=(), pool_strides=()), (3, 7, 7))
    x = torch.randn(1, 3, 7, 7)
    with torch.no_grad():
        lhs = unpooled.conv(2 * x) - 2 * unpooled.conv(x)
        torch.testing.assert_close(lhs, -unpooled.conv(torch.zeros_like(x)), atol=1e-4, rtol=1e-4)


def test_image_and_vector_both_change_the_output():
    torch.manual_seed(2)
    model = ActorCritic(ModelConfig())
    image, vector = torch.randn(1, 3, 15, 15), torch.randn(1, 3)
    with torch.no_grad():
        base = model(image, vector)[1]
        assert not torch.allclose(model(image + 1.0, vector)[1], base)
        assert not torch.allclose(model(image, vector + 1.0)[1], base)


def test_channels_last_gives_the_same_outputs():
    torch.manual_seed(3)
    model = ActorCritic(ModelConfig())
    image, vector = torch.randn(4, 3, 15, 15), torch.randn(4, 3)
    with torch.no_grad():
        expected = model(image, vector)
        model = model.to(memory_format=torch.channels_last)
        got = model(image.contiguous(memory_format=torch.channels_last), vector)
    torch.testing.assert_close(got[0], expected[0], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(got[1], expected[1], atol=1e-5, rtol=1e-4)


def test_masked_moves_are_exactly_those_the_worlds_move_rule_blocks():
    # The oracle: the world's one move rule (planners.astar.move_cost, no corner cutting) on the 3 x 3 cells
    # around the agent, for every one of the 2^8 obstacle patterns; the masked network's other logits are the
    # unmasked network's.
    import itertools

    import numpy as np

    from mapper_pbt.learning.model import MASKED_LOGIT
    from mapper_pbt.world.actions import ACTION_DELTAS
    from mapper_pbt.world.planners.astar import move_cost

    torch.manual_seed(0)
    plain = ActorCritic(ModelConfig())
    masked = ActorCritic(ModelConfig(mask_blocked_moves=True))
    masked.load_state_dict(plain.state_dict())
    patterns = [p for p in itertools.product((False, True), repeat=9) if not p[4]]  # the agent's cell is free
    images = torch.rand(len(patterns), 3, 15, 15) * 2.0 - 0.5  # channel 0 elsewhere: any value but -1
    expected = np.zeros((len(patterns), 9), dtype=bool)
    for k, pattern in enumerate(patterns):
        cells = np.array(pattern).reshape(3, 3)
        images[k, 0, 6:9, 6:9] = torch.from_numpy(np.where(cells, -1.0, 1.0))
        cost = np.where(cells, np.inf, 1.0)
        for action, (dr, dc) in enumerate(ACTION_DELTAS):
            expected[k, action] = action != 0 and not move_cost(cost, 1, 1, int(dr), int(dc), 1.0, False) < np.inf
    vectors = torch.randn(len(patterns), 3)
    with torch.no_grad():
        (logits, values), (free, free_values) = masked(images, vectors), plain(images, vectors)
    blocked = (logits == MASKED_LOGIT).numpy()
    np.testing.assert_array_equal(blocked, expected)
    assert torch.equal(logits[~torch.from_numpy(expected)], free[~torch.from_numpy(expected)])
    assert torch.equal(values, free_values)
    assert expected.any(axis=0)[1:].all() and not expected[:, 0].any()  # every move is blocked somewhere
    assert "move_selector" not in masked.state_dict()  # weights are interchangeable with the paper's network


@pytest.mark.parametrize("seed", [0, 1])
def test_occupied_mask_removes_exactly_the_moves_into_an_entity_and_the_world_blocks_each_of_them(seed):
    # The oracle is the world itself: on crowded random worlds, the moves the mask removes are those whose
    # target cell holds another entity in the world's own positions (not its images), and an agent made to take
    # one is blocked with a collision (the world's rule: a cell occupied at the previous step blocks the mover).
    import numpy as np

    from mapper_pbt.config import env_config_from_kwargs
    from mapper_pbt.learning.model import MASKED_LOGIT
    from mapper_pbt.world.actions import ACTION_DELTAS
    from mapper_pbt.world.batched import BatchedWorld

    config = env_config_from_kwargs(map="random", random_height=10, random_width=12, random_density=0.15,
                                    num_agents=14, num_dynamic=10, goal_range=None)
    world = BatchedWorld(config, num_worlds=2, seed=seed)
    world.reset()
    torch.manual_seed(seed)
    model = ActorCritic(ModelConfig(mask_occupied_moves=True))
    plain = ActorCritic(ModelConfig())
    plain.load_state_dict(model.state_dict())
    rng = np.random.default_rng(seed)
    height, width = world.maps[0].obstacles.shape
    tried = 0
    for _ in range(60):
        images, vectors = torch.from_numpy(world.images), torch.from_numpy(world.vectors)
        with torch.no_grad():
            logits, _ = model(images, vectors)
            free, _ = plain(images, vectors)
        masked = (logits == MASKED_LOGIT).numpy().reshape(2, 14, 9)
        assert torch.equal(logits[logits != MASKED_LOGIT], free[logits != MASKED_LOGIT])
        actions = rng.integers(0, 9, size=(2, 14))
        for b in range(2):
            others = {tuple(c) for c in world.dyn_pos[b]}
            others |= {tuple(world.agent_pos[b, j]) for j in range(14) if world.agent_visible[b, j]}
            for i in range(14):
                if not world.agent_visible[b, i]:
                    continue
                r, c = world.agent_pos[b, i]
                expected = [a != 0 and 0 <= r + dr < height and 0 <= c + dc < width and (r + dr, c + dc) in others
                            for a, (dr, dc) in enumerate(ACTION_DELTAS.tolist())]
                assert masked[b, i].tolist() == expected, (b, i)
                if any(expected) and not world.agent_done[b, i] and rng.random() < 0.5:
                    actions[b, i] = int(rng.choice(np.flatnonzero(expected)))
        before, chosen = world.agent_pos.copy(), actions.copy()
        active = ~world.agent_done.copy()
        result = world.step(actions.reshape(-1))
        collision = result.collision.reshape(2, 14)
        for b in range(2):
            if world.t[b] == 0:
                continue  # its episode ended at this step and the world reset
            for i in range(14):
                if active[b, i] and masked[b, i, chosen[b, i]]:
                    tried += 1
                    assert tuple(world.agent_pos[b, i]) == tuple(before[b, i])
                    # blocked (a diagonal past a static corner into an entity counts as static: 1)
                    assert collision[b, i] in (1, 2, 3), collision[b, i]
    assert tried > 50  # the crowd made the agents try many masked moves
