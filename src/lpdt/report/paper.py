"""The paper's own Table 1 (return on the test tasks, full data, K* = 5; mean ± std over 3 seeds).

Transcribed from the paper's LaTeX source. Its Prompt-DT, CORRO, CSRO and Meta-DT numbers are taken
from the Meta-DT paper (Wang et al., 2024); its MW Reach-v2 numbers are LPDT's own reproduction (our
Reach is Meta-World 3.x's ``reach-v3``). Keys are lpdt's method names (:mod:`lpdt.methods`); the paper's
LPDT-Rein-Classifier is lpdt's ``lpdt-rein``.
"""

from __future__ import annotations

PAPER_TABLE1: dict[str, dict[str, tuple[float, float]]] = {
    "prompt-dt": {"cheetah_dir": (960.32, 17.07), "cheetah_vel": (-133.78, 18.24), "ant_dir": (678.07, 68.74),
                  "point_robot": (-7.99, 0.46), "reach": (2906.67, 33.16)},
    "prompt-rein": {"cheetah_dir": (991.10, 30.59), "cheetah_vel": (-114.06, 22.51), "ant_dir": (702.24, 36.89),
                    "point_robot": (-7.77, 0.90), "reach": (3008.25, 77.81)},
    "corro": {"cheetah_dir": (628.64, 61.11), "cheetah_vel": (-111.47, 36.97), "ant_dir": (381.42, 13.83),
              "point_robot": (-7.76, 0.18)},
    "csro": {"cheetah_dir": (641.05, 129.54), "cheetah_vel": (-129.00, 24.24), "ant_dir": (417.37, 39.70),
             "point_robot": (-19.42, 2.10)},
    "meta-dt": {"cheetah_dir": (874.91, 73.45), "cheetah_vel": (-52.42, 8.11), "ant_dir": (961.27, 18.07),
                "point_robot": (-6.90, 0.11), "reach": (1418.39, 6.01)},
    "lpdt-classifier": {"cheetah_dir": (1121.68, 25.13), "cheetah_vel": (-55.15, 15.82),
                        "ant_dir": (782.25, 30.39), "point_robot": (-8.19, 0.46), "reach": (2903.43, 55.09)},
    "lpdt-infonce": {"cheetah_dir": (1118.95, 35.14), "cheetah_vel": (-57.56, 9.55), "ant_dir": (775.79, 35.28),
                     "point_robot": (-9.06, 0.22), "reach": (2946.88, 92.18)},
    "lpdt-rein": {"cheetah_dir": (1131.94, 51.09), "cheetah_vel": (-95.02, 10.58), "ant_dir": (769.52, 69.40),
                  "point_robot": (-7.30, 0.35), "reach": (3023.38, 178.49)},
    "lpdt-rein-infonce": {"cheetah_dir": (1113.96, 20.52), "cheetah_vel": (-96.07, 5.33),
                          "ant_dir": (759.54, 10.95), "point_robot": (-7.37, 0.27), "reach": (2614.41, 27.57)},
}
"""Method -> family -> (mean, std) of the paper's Table 1 (a missing family: the paper has no number)."""

PAPER_TABLE1_SOURCE = ("the paper's Table 1 (3 seeds, full data, K* = 5; its Prompt-DT, CORRO, CSRO and Meta-DT "
                       "rows are the Meta-DT paper's numbers, its MW Reach-v2 column LPDT's reproduction)")

PAPER_ROWS: dict[str, str] = {
    "prompt-dt": "Prompt-DT", "prompt-rein": "Prompt-Rein", "corro": "CORRO", "csro": "CSRO", "meta-dt": "Meta-DT",
    "lpdt-classifier": "LPDT-Classifier", "lpdt-infonce": "LPDT-InfoNCE", "lpdt-rein": "LPDT-Rein-Classifier",
    "lpdt-rein-infonce": "LPDT-Rein-InfoNCE",
}
"""lpdt's method name -> the paper's row name, in the paper's row order."""

PAPER_COLUMNS: dict[str, str] = {"cheetah_dir": "Cheetah-dir", "cheetah_vel": "Cheetah-vel", "ant_dir": "Ant-dir",
                                 "point_robot": "Point-robot", "reach": "MW Reach-v2"}
"""lpdt's family -> the paper's column name, in the paper's column order."""

PAPER_MARKS: dict[tuple[str, str], str] = {
    ("lpdt-rein", "cheetah_dir"): "best", ("lpdt-classifier", "cheetah_dir"): "second",
    ("meta-dt", "cheetah_vel"): "best", ("lpdt-classifier", "cheetah_vel"): "second",
    ("meta-dt", "ant_dir"): "best", ("lpdt-classifier", "ant_dir"): "second",
    ("meta-dt", "point_robot"): "best", ("lpdt-rein", "point_robot"): "second",
    ("lpdt-rein", "reach"): "best", ("prompt-rein", "reach"): "second",
}
"""The paper's own highlights in its Table 1 (``\\bestSc`` green, ``\\secondbestSc`` blue), as printed."""

