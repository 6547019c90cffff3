import gymnasium, roundabout_env                    # importing roundabout_env registers SMIRLRoundabout-v0
from irl import load_demonstrations, learn_reward
from irl.rl.wrappers import LearnedRewardWrapper
from roundabout_env.synthetic import SYNTHETIC_SCENARIO, default_root

demos = load_demonstrations(default_root(), SYNTHETIC_SCENARIO, "NID")   # or an INTERACTION root, e.g. SR
reward, history = learn_reward(demos.split("train"), progress=False)      # sample, re-distribute, fit
print(reward.normalized_weights())                                       # the learned trade-off, a_lon = 1
env = LearnedRewardWrapper(gymnasium.make("SMIRLRoundabout-v0"), reward)  # the env scores with it
obs, info = env.reset(seed=0); obs, r, terminated, truncated, info = env.step(env.action_space.sample())
