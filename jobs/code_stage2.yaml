# The authors' released code's recipe, stage 2 (jobs/code_stage1.yaml says what the family follows): the paper's
# second stage (32x32, 20 agents, 30 dynamic obstacles, goals anywhere), one network per agent as the code has it
# (population 20, each member one slot of every world), from a stage-1 run of the same recipe:
#   mapper-pbt train jobs/code_stage2.yaml --init-from results/code1 --run-id code2
# Fewer members (--set population.size=4: each drives 5 of the 20 agents) is this project's cheaper variant,
# measured against 20 in docs/experiments/code_recipe.md.

env:
  world:
    non_cooperative_share: 0.6  # the code (the paper: 50 %)
    dynamic_patience: null      # the code's obstacles keep a goal until they reach it
  guidance:
    mode: carrot                # the code: A* every step around what is in view, waypoint 3 cells ahead
                                # (carrot_lookahead's default)
  reward:
    preset: code                # the code's reward table (jobs/code_stage1.yaml)

a2c:
  returns: monte_carlo          # the code: one update per agent per episode
  recipe: paper                 # the code: raw advantages, reward scale 1, no clipping
  value_coef: 0.001             # the code's value weight
  entropy_reduction: episode_sum  # the code: 0.01 x the entropy summed over the agent's episode

evolution:
  interval_episodes: 100        # the code's interval (the paper: K = 50)

population:
  interaction: shared           # one network per agent: 20 members, one slot each of every 20-agent world
  size: 20                      # the code: one network (and one Adam) per agent of the 20
  member_cpus: 0.1              # 20 actors share this machine's cores; on a cluster give each a core
  worlds_per_worker: 1          # the code plays one world; 20 hosts x 1 world x 20 agents per step

curriculum:
  - name: stage2
    world:
      map: "32_32"              # paper and code stage 2
      num_agents: 20            # paper and code stage 2
      num_dynamic: 30           # paper and code stage 2
      goal_range: null          # goals anywhere
