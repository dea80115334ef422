# The authors' released code's recipe, stage 2 (jobs/code_stage1.yaml says what the family follows): the paper's
# second stage (32x32, 20 agents, 30 dynamic obstacles, goals anywhere), one network per agent as the code has it
# (population 20, each member one slot of every world), from a stage-1 run of the same recipe:
#   mapper-pbt train jobs/code_stage2.yaml --init-from results/code1 --run-id code2
# Fewer members (--set population.size=4: each drives 5 of the 20 agents) is this project's cheaper variant,
# measured against 20 in docs/experiments/code_recipe/README.md.

extends: code_stage1.yaml       # the code's world (60 % blind obstacles that keep their goals), guidance (carrot),
                                # reward table, learner (Monte Carlo returns, raw advantages, value weight 0.001,
                                # entropy summed over the episode) and evolution interval (100 episodes)

population:
  size: 20                      # the code: one network (and one Adam) per agent of the 20; with code_stage1's
                                # shared population, each member holds one slot of every 20-agent world
  member_cpus: 0.1              # 20 actors share this machine's cores; on a cluster give each a core
  worlds_per_worker: 1          # the code plays one world; 20 hosts x 1 world x 20 agents per step

curriculum:
  - stage: stage2               # paper and code stage 2: 32x32 map, 20 agents, 30 dynamic obstacles, goals anywhere
