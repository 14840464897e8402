"""``lpdt report``: statistics a reviewer can trust over ``runs/*/eval/<checkpoint>.json``.

- ``load``: read each run's eval file, config, metrics and parameter counts (one line per unusable file);
- ``stats``: per-task means, mean ± std, percentile bootstrap CIs, IQM, normalised scores;
- ``cells``: runs equal but for the training seed, and their method labels;
- ``aggregate``: rliable IQM / mean / probability of improvement / performance profiles;
- ``compute``: the paper's Table 7 (parameters, training time to a target, inference time);
- ``tables``: markdown and LaTeX (Table 1, Table 3, cells, aggregates, compute);
- ``plots``: PNG learning curves, return vs data ratio, aggregates, profiles;
- ``build``: all of it for the CLI (``build_report``, ``render``, ``to_json``).
"""
