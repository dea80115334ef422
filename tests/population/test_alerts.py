"""The reward-hacking alert: a pure rule, and the coordinator's progress line and `alerts` rows."""

from pages import EXPERIMENTS, script
from runs import scripted_report

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.learning import checkpoint
from mapper_pbt.population.alerts import reward_hacking
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.local import LocalHandle


def test_rule_fires_only_when_return_rises_and_success_falls():
    rising_failing = [(float(g), 0.5 - 0.02 * g) for g in range(10)]
    assert reward_hacking(rising_failing, 10, 3).member_id == 3
    assert reward_hacking(rising_failing[:9], 10, 3) is None  # not a full window yet
    rising_succeeding = [(float(g), 0.5 + 0.02 * g) for g in range(10)]
    assert reward_hacking(rising_succeeding, 10, 0) is None
    falling_failing = [(-float(g), 0.5 - 0.02 * g) for g in range(10)]
    assert reward_hacking(falling_failing, 10, 0) is None
    flat_noise = [(float(g % 2), 0.5 - 0.001 * g) for g in range(10)]  # success drop below the threshold
    assert reward_hacking(flat_noise, 10, 0) is None



def test_a_slow_drift_fires_the_slow_rule_over_twice_the_window():
    # The paper's plain A2C collapsing (docs/experiments/alerts/README.md): success 0.12 -> 0.00 over 40 generations,
    # 0.015 a window of 10 (the fast rule wants 0.05), while the return climbs.
    drift = [(-35.0 + 0.5 * g, max(0.0, 0.12 - 0.003 * g) + (0.004 if g % 2 else -0.004)) for g in range(40)]
    fired = [(g, reward_hacking(drift[:g + 1], 10, -1)) for g in range(40)]
    fired = [(g, a) for g, a in fired if a is not None]
    assert fired, "the slow rule never fired on a fall of 0.12"
    first_generation, first = fired[0]
    assert first_generation == 19  # the first full slow window
    assert first.kind == "slow reward hacking" and first.window == 20 and first.success_change < -0.025
    assert first.message.startswith("slow reward hacking? population: return +")
    assert all(a.kind == "slow reward hacking" for _, a in fired)  # never 0.05 within one window
    assert reward_hacking(drift[:19], 10, -1) is None  # not a full slow window yet
    # Noise about a steady success (what a learning run's plateau looks like) fires neither rule.
    plateau = [(float(g % 3), 0.97 + (0.02 if g % 4 == 0 else -0.01)) for g in range(200)]
    assert all(reward_hacking(plateau[:g + 1], 10, -1) is None for g in range(200))
    # A drop that is large in share but tiny in absolute terms (0.02 -> 0.01, early noise) does not fire.
    early = [(float(g), 0.02 if g < 10 else 0.01) for g in range(20)]
    assert reward_hacking(early, 10, -1) is None


def test_the_rule_on_this_projects_own_curves_catches_every_collapse_and_no_run_that_learnt():
    analysis = script("alerts")
    table = analysis.replay(analysis.curves())
    fired = table["fast alert"].notna() | table["slow alert"].notna()
    collapsed = table["success last 20"] < table["success first 20"] - 0.05
    # One collapse is a crash, not reward hacking, and not this rule's to see: the explore arm's seed 1 (a
    # learning rate explored to 3.6 times the preset's and copied to every member), whose success and return
    # fell together in one generation (0.42 -> 0.02, +4.7 -> -8.1), so the rule, which wants the return rising
    # while success falls, stays quiet on the population's curve.
    crashed = table.run == "code-mask-explore-s1"
    curve = analysis.curves().query("run == 'code-mask-explore-s1'").set_index("generation")
    assert curve.ret[66] < curve.ret[65] - 10 and curve.success[66] < curve.success[65] - 0.3
    assert collapsed[crashed].all() and not fired[crashed].any()
    assert collapsed.sum() >= 5 and table.learnt.sum() >= 15  # the compact curves are there
    # One collapse is a drift under the slow rule's floor (docs/experiments/alerts/README.md, its limits): Algorithm 1
    # with the paper's plain loss, seed 2 (docs/experiments/recipe/README.md, section 1c), from the random policy's
    # 0.09 to 0 over about 100 generations, never 0.025 in a 20-generation window of the population's curve (its
    # seeds 0 and 1 fell faster and fire). The run's own alerts, on its members' noisier points, fired.
    drifted = table.run == "algorithm1-paper-s2"
    assert collapsed[drifted].all() and not fired[drifted].any()
    assert fired[table.run.isin(["algorithm1-paper-s0", "algorithm1-paper-s1"])].all()
    assert fired[collapsed & ~crashed & ~drifted].all(), table[collapsed & ~crashed & ~drifted & ~fired].run.tolist()
    # Every run that learnt is quiet but one: the explore arm's seed 0 (docs/experiments/code_recipe), on which
    # the slow rule fires on drops just above its floor while it still learnt (the alerts page states it).
    explored = table.run.str.startswith("code-mask-explore")
    assert not fired[table.learnt & ~explored].any(), table[table.learnt & ~explored & fired].run.tolist()
    assert fired[explored & table.learnt].tolist() == [True]
    seed0 = table.set_index("run").loc["code-mask-explore-s0"]
    page = " ".join((EXPERIMENTS / "code_recipe" / "README.md").read_text().split())
    assert f"(success {seed0['success last 20']:.2f} over its last 20 generations)" in page
    # The paper's plain A2C (shared-paper) collapses slowly: only the slow rule sees it.
    paper = table[table.run.str.startswith("shared-paper")]
    assert len(paper) == 2 and paper["fast alert"].isna().all() and paper["slow alert"].notna().all()

class Hacker:
    """Member 1's return climbs while its success falls from generation 4 on; member 0 is steady."""

    def __init__(self, member_id, run_dir):
        self.member_id, self.run_dir = member_id, run_dir

    def run_generation(self, generation, stage_index, wall_time_s=0.0):
        hacking = self.member_id == 1 and generation >= 4
        ret = 10.0 + (generation if hacking else 0.0)
        success = 0.8 - (0.05 * (generation - 3) if hacking else 0.0)
        return scripted_report(self.member_id, generation, stage_index, ret, ret, success, 100, False)

    def get_state(self):
        return {}

    def set_state(self, state):
        pass

    def save_checkpoint(self, generation):
        return str(checkpoint.save_member(self.run_dir, generation, self.member_id, {}))

    def request_stop(self):
        pass


def test_coordinator_reports_the_alert_in_the_progress_line_and_the_alerts_table(tmp_path):
    config = load_config(None, ["population.size=2", "run.alert_window=6", "evolution.enabled=false",
                                "run.max_agent_steps=1000"])
    handles = {i: LocalHandle(Hacker(i, tmp_path)) for i in (0, 1)}
    coordinator = Coordinator(config, tmp_path, "run", 0, members=handles)
    lines = [coordinator.step().progress for _ in range(5)]
    assert coordinator.done and "max_agent_steps = 1000" in coordinator.done_reason  # 5 x 2 x 100 steps
    assert not any("ALERT" in line for line in lines)
    coordinator.config = load_config(None, ["population.size=2", "run.alert_window=6", "evolution.enabled=false"])
    coordinator.done = False
    lines = [coordinator.step().progress for _ in range(4)]
    alerted = [line for line in lines if "ALERT" in line]
    assert alerted and "member 1" in alerted[0]
    alerts = results.read(tmp_path, "alerts")
    assert set(alerts.member_id) <= {1, -1} and 1 in set(alerts.member_id)
    assert (alerts.return_change > 0).all() and (alerts.success_change < -0.05).all()
    assert len(alerts[alerts.member_id == 1]) == 1  # once per window, not every generation


class BothHack(Hacker):
    """Every member's return climbs while its success falls from generation 4 on."""

    def run_generation(self, generation, stage_index, wall_time_s=0.0):
        hacking = generation >= 4
        ret = 10.0 + (generation if hacking else 0.0)
        success = 0.8 - (0.05 * (generation - 3) if hacking else 0.0)
        return scripted_report(self.member_id, generation, stage_index, ret, ret, success, 100, False)


class OneHacks(Hacker):
    """Member 1's return climbs while its success falls; member 0's success rises as fast: the population's
    mean success holds."""

    def run_generation(self, generation, stage_index, wall_time_s=0.0):
        change = 0.03 * max(generation - 3, 0)
        ret = 10.0 + (generation if self.member_id == 1 else 0.0)
        success = 0.8 - change if self.member_id == 1 else 0.6 + change
        return scripted_report(self.member_id, generation, stage_index, ret, ret, success, 100, False)


def test_stop_on_alert_ends_the_run_at_the_population_alert_and_keeps_its_checkpoints(tmp_path):
    def run(root, hacker, stop):
        config = load_config(None, ["population.size=2", "run.alert_window=6", "evolution.enabled=false",
                                    f"run.stop_on_alert={stop}", "run.max_generations=12"])
        coordinator = Coordinator(config, root, "run", 0, members={i: LocalHandle(hacker(i, root)) for i in (0, 1)})
        lines = []
        while not coordinator.done:
            lines.append(coordinator.step().progress)
        return coordinator, lines

    stopped, lines = run(tmp_path / "stop", BothHack, True)
    alerts = results.read(tmp_path / "stop", "alerts")
    first = int(alerts[alerts.member_id == -1].generation.min())
    assert stopped.generation == first + 1 and len(lines) == first + 1  # ended after the alerting generation
    assert stopped.done_reason.startswith("run.stop_on_alert: reward hacking? population: return +")
    assert checkpoint.latest_complete(tmp_path / "stop") == first
    # Off (the default), or with one member hacking and the population's success holding, it goes on.
    assert run(tmp_path / "off", BothHack, False)[0].generation == 12
    one, _ = run(tmp_path / "one", OneHacks, True)
    assert one.generation == 12 and "max_generations" in one.done_reason
    assert set(results.read(tmp_path / "one", "alerts").member_id) == {1}
