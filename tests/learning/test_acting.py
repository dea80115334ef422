"""A policy acts the way it was trained unless told otherwise: the acting fields, overrides on the command
line and in load_policy, the labelled variant mapper-general, and what export records as trained acting."""

from __future__ import annotations

import dataclasses

import pytest

from mapper_pbt import cli, load_policy
from mapper_pbt.config import ConfigError, load_config
from mapper_pbt.learning import acting, policies
from mapper_pbt.learning.policy_io import load_checkpoint, policy_controller, with_acting
from mapper_pbt.results import tables as results

TINY_SUITE = """
name: tiny
seed: 3
episodes_per_chunk: 2
observation: {view_radius: 7}
settings:
  - {name: small, map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5, episodes: 2, time_limit: 24}
"""


def test_acting_fields_parse_apply_and_label():
    override = acting.parse(["model.mask_blocked_moves=true", "guidance.mode=carrot"])
    assert override == (("guidance.mode", "carrot"), ("model.mask_blocked_moves", True))
    assert acting.label(override) == "guidance.mode=carrot, model.mask_blocked_moves=true"
    config = acting.apply(load_config(None, []), override)
    assert config.env.guidance.mode == "carrot" and config.model.mask_blocked_moves is True
    assert acting.acting_of(config)["guidance.mode"] == "carrot"
    assert acting.without_noops(load_config(None, []), (("guidance.mode", "waypoints"),)) == ()
    assert acting.label(()) == ""


@pytest.mark.parametrize("texts, message", [
    (["a2c.lr=1e-3"], "'a2c.lr' is not an acting field"),
    (["guidance.mode"], "expected FIELD=VALUE"),
    (["guidance.mode=teleport"], "guidance.mode"),
])
def test_bad_overrides_are_one_line_errors_naming_the_field(texts, message):
    with pytest.raises(ConfigError, match=message):
        acting.apply(load_config(None, []), acting.parse(texts))


def test_a_policy_acts_as_trained_unless_overridden():
    mapper = load_checkpoint("mapper")
    assert mapper.acting_override == () and "acting off-training" not in mapper.describe()
    carrot = with_acting(mapper, acting.parse(["guidance.mode=carrot"]))
    assert carrot.config.env.guidance.mode == "carrot" and carrot.acting_override == (("guidance.mode", "carrot"),)
    assert "[acting off-training: guidance.mode=carrot]" in carrot.describe()
    # the mask is the network's: the controller built with the override masks, the plain one does not
    assert policy_controller(mapper, carrot.config.env, act=acting.parse(["model.mask_blocked_moves=true"])) \
        .policy.model.mask_blocked_moves
    policy = load_policy("mapper", act={"model.mask_blocked_moves": True})
    assert policy.checkpoint.acting_override == (("model.mask_blocked_moves", True),)
    assert load_policy("mapper").checkpoint.config.model.mask_blocked_moves is False
    with pytest.raises(ConfigError, match="not an acting field"):
        load_policy("mapper", act={"a2c.lr": 1.0})


def test_an_acting_field_newer_than_a_manifest_is_read_as_its_default_there():
    # mapper-code's manifest predates model.mask_occupied_moves: it trained without it, so acting with it is an
    # override, labelled, and acting without it is none.
    code = load_checkpoint("mapper-code")
    assert "model.mask_occupied_moves" not in code.trained_acting and code.acting_override == ()
    occupied = with_acting(code, acting.parse(["model.mask_occupied_moves=true"]))
    assert occupied.acting_override == (("model.mask_occupied_moves", True),)
    assert "[acting off-training: model.mask_occupied_moves=true]" in occupied.describe()
    assert acting.default_of("model.mask_occupied_moves") is False
    assert acting.default_of("guidance.mode") == "waypoints"


def test_mapper_general_is_a_labelled_variant_of_mappers_training():
    general = load_checkpoint("mapper-general")
    assert general.trained_acting["guidance.mode"] == "waypoints"
    assert general.trained_acting["model.mask_blocked_moves"] is False
    assert general.acting_override == (("guidance.mode", "carrot"), ("model.mask_blocked_moves", True))
    manifest = policies.read_manifest(policies.find("mapper-general"))
    assert manifest["acting_override"] == "guidance.mode=carrot, model.mask_blocked_moves=true"


def test_export_takes_the_trained_acting_of_the_source_when_the_run_trained_only_its_critic():
    mapper = load_checkpoint("mapper")
    carrot = acting.apply(mapper.config, acting.parse(["guidance.mode=carrot"]))
    warm = carrot.model_copy(update={"a2c": carrot.a2c.model_copy(update={"critic_warmup_updates": 100})})
    ckpt = dataclasses.replace(mapper, config=warm, trained_acting=None)
    critic_only = policies.trained_acting(ckpt, {"learner": {"updates": 40}}, {"spec": "mapper"})
    assert critic_only == acting.acting_of(mapper.config)  # the actor is mapper's, trained with waypoints
    trained = policies.trained_acting(ckpt, {"learner": {"updates": 400}}, {"spec": "mapper"})
    assert trained["guidance.mode"] == "carrot"  # it trained its actor with carrot guidance itself


def test_eval_act_is_its_own_labelled_method_and_the_default_acts_as_trained(tmp_path, capsys):
    suite = tmp_path / "tiny.yaml"
    suite.write_text(TINY_SUITE)
    common = ["eval", "--suite", str(suite), "--workers", "0", "--output", str(tmp_path)]
    assert cli.main([*common, "--method", "mapper", "--method", "mapper-general", "--run-id", "plain"]) == 0
    assert cli.main([*common, "--method", "mapper", "--run-id", "off", "--act", "guidance.mode=carrot",
                     "--act", "model.mask_blocked_moves=true"]) == 0
    plain = results.read(tmp_path / "plain", "eval").set_index(["method", "episode"]).sort_index()
    off = results.read(tmp_path / "off", "eval").set_index(["method", "episode"]).sort_index()
    label = "guidance.mode=carrot, model.mask_blocked_moves=true"
    assert plain.loc["mapper", "acting_override"].isna().all()
    assert (plain.loc["mapper-general", "acting_override"] == label).all()
    assert set(off.index.get_level_values(0)) == {f"mapper [acting: {label}]"}
    assert (off["acting_override"] == label).all()
    # the override acted: with the mask no move into a static obstacle is ever taken
    assert (off["collisions_static"] == 0).all() and (plain.loc["mapper-general", "collisions_static"] == 0).all()
    assert f"mapper [acting: {label}]" in capsys.readouterr().out


def test_init_from_records_the_source_weights_digest_and_trained_acting():
    """Every number tied to its data (issue 25): a run --init-from a policy names the very weights it took."""
    from mapper_pbt.learning.policy_io import weights_digest
    from mapper_pbt.population.train import initial_weights

    config = load_config(None, ['env.guidance.mode=carrot', 'model.mask_blocked_moves=true'])
    weights, record = initial_weights("mapper-general", config)
    assert record["weights_digest"] == weights_digest(load_checkpoint("mapper-general").weights) \
        == weights_digest(weights)
    assert record["trained_acting"]["guidance.mode"] == "waypoints"  # mapper-general's actor trained so


def test_eval_act_without_a_learned_method_is_refused_in_one_line(tmp_path, capsys):
    suite = tmp_path / "tiny.yaml"
    suite.write_text(TINY_SUITE)
    code = cli.main(["eval", "--suite", str(suite), "--workers", "0", "--output", str(tmp_path), "--method",
                     "lra_star", "--act", "guidance.mode=carrot"])
    err = capsys.readouterr().err
    assert code == 2 and "--act 'guidance.mode=carrot': only learned policies" in err and "Traceback" not in err


def test_render_act_plays_otherwise_and_says_so(tmp_path, capsys):
    out = tmp_path / "episode.html"
    assert cli.main(["render", "--policy", "mapper", "--act", "model.mask_blocked_moves=true", "--map", "20_20",
                     "--agents", "4", "--dynamic", "2", "--steps", "6", "--output", str(out)]) == 0
    assert "acting off-training: model.mask_blocked_moves=true" in out.read_text()
    code = cli.main(["render", "--policy", "lra_star", "--act", "guidance.mode=carrot", "--output",
                     str(tmp_path / "x.gif")])
    assert code == 2 and "--act: only for a learned policy" in capsys.readouterr().err


def test_the_report_labels_rows_that_acted_otherwise_than_trained():
    """A variant's rows (acting_override) are named so in every table and figure of the report, and are never
    averaged with the same method's rows that acted as trained."""
    import pandas as pd

    from mapper_pbt.analysis.frames import eval_summary, method_column, method_columns, table1_details

    assert method_column("mapper", "sampled") == "mapper (sampled)"
    assert method_column("mapper-general", "sampled", "guidance.mode=carrot") == \
        "mapper-general (sampled) [acting: guidance.mode=carrot]"
    assert method_column("mapper [acting: guidance.mode=carrot]", "sampled", "guidance.mode=carrot") == \
        "mapper [acting: guidance.mode=carrot] (sampled)"  # eval --act named it already
    rows = pd.DataFrame([
        {"suite": "s", "setting": "a", "map": "20_20", "num_agents": 4, "num_dynamic": 2, "method": "m",
         "acting": "sampled", "acting_override": override, "status": "ok", "success_rate": value,
         "all_success": value == 1.0, "collision_rate": 0.0, "collisions_static": 0.0, "collisions_agent": 0.0,
         "collisions_dynamic": 0.0, "makespan": 10.0, "extra_time_ratio": 0.1, "step_time_ms": 1.0,
         "checkpoint": None, "episode": episode}
        for override, value in ((None, 1.0), ("model.mask_blocked_moves=true", 0.5)) for episode in range(2)])
    summary = eval_summary(rows)
    assert sorted(zip(method_columns(summary), summary.success_rate, strict=True)) == [
        ("m (sampled)", 1.0), ("m (sampled) [acting: model.mask_blocked_moves=true]", 0.5)]
    variant = "m (sampled) [acting: model.mask_blocked_moves=true]"
    assert sorted(method_columns(rows)) == ["m (sampled)"] * 2 + [variant] * 2
    assert sorted(table1_details(summary).acting) == ["sampled", "sampled [acting: model.mask_blocked_moves=true]"]
