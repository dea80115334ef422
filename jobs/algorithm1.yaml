# The paper's Algorithm 1 as written, on its first curriculum stage (issue 25): everything of jobs/stage1.yaml
# (the paper's numbers and population: 4 members sharing worlds of 4 agents, so each agent has its own network),
# with Monte-Carlo returns and one update per episode, and selection by the discounted accumulated return.
#   mapper-pbt train jobs/algorithm1.yaml --set run.max_agent_steps=1500000 --set run.max_wall_time_s=null
# The shipped policies use n-step bootstrapped returns and the undiscounted R_i instead (docs/deviations.md).
# The loss keeps this project's shaping (a2c.recipe: stable: reward scale 0.1, normalised advantages, gradient
# clipping); Algorithm 1's plain loss as well is --set a2c.recipe=paper (the recipe experiment's algorithm1-paper
# arm; docs/experiments/recipe/README.md, section 1c, reports both).

extends: stage1.yaml

a2c:
  returns: monte_carlo          # Algorithm 1: R_t = sum_k gamma^k r_(t+k) to the episode's end, one update per
                                # episode of every world (no bootstrap, no n-step cut)

evolution:
  fitness: discounted_return    # Algorithm 1: R_i = sum_t gamma^t r_i^t, accumulated over the K episodes
