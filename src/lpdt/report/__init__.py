"""Tables (markdown / LaTeX) of evaluation results."""
