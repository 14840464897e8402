"""lpdt: few-shot offline meta-RL with prompt decision transformers (LPDT).

Importing the package has no side effects beyond defining modules; task
families register their Gymnasium ids when :mod:`lpdt.envs` is imported.
"""

__version__ = "0.1.0"
