"""``--plugin baselines.plugin``: registers CIOC and Opt-IRL on import, for runs from a tree whose package
is not installed with this pyproject's entry points."""
from baselines import register

register()
