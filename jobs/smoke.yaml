# Smoke run: the whole train command end to end (members, rollouts, updates, selection, results) on a
# 2-core laptop in well under 2 minutes. Not a training run: nothing is expected to learn.
#   mapper-pbt train jobs/smoke.yaml
# Every other value is the default (the paper's setting, see mapper_pbt/config/).

env:
  world:
    time_limit: 32        # steps per episode: an episode ends after 32 steps even if agents wander (the
                          # default, 4 x the longest A* path, could run ~60 steps on 20_20)

curriculum:
  - name: smoke           # one stage, so the run never switches maps
    world:
      map: "20_20"        # the paper's stage-1 map, the smallest bundled one
      num_agents: 2       # the fewest that still exercise agent-agent conflicts
      num_dynamic: 2      # one cooperative and one non-cooperative obstacle (share 0.5)
      goal_range: 5       # starts within 5 cells of their goals, so some agents arrive within 32 steps

a2c:
  n_steps: 8              # 4 updates per 32-step episode: the learner runs, for little compute

evolution:
  interval_episodes: 2    # K = 2 episodes per member per generation, so a generation takes seconds

population:
  size: 2                 # the smallest population with a selection (one winner, one candidate loser)
  member_cpus: 0.5        # two members fit on one core and leave the other to the driver and the OS
  worlds_per_worker: 2    # 2 worlds x 2 agents = a batch of 4 agent-steps per time step

run:
  max_generations: 2      # one selection between two generations is enough to exercise evolution
  max_wall_time_s: 100    # a guard: stop after 100 s even if something is slower than expected
