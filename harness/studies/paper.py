"""The paper's Tables 1-4 (ITAE, IAE, ISE) as printed. They are not time integrals in seconds
(docs/plant-and-scenarios.md), so only their orderings and ratios are compared with ours."""

PAPER_TABLES = {
    1: {"PID": (309.3860, 100.429, 5.5939), "D2SMC": (120.8765, 55.4535, 3.6689),
        "ARBFNN-C2SMC": (21.4102, 15.9799, 2.0412)},
    2: {"PID": (1054.3, 1583.8, 749.314), "D2SMC": (118.6571, 20.8729, 0.5459),
        "ARBFNN-C2SMC": (34.9895, 5.3656, 0.0089)},
    3: {"PID": (309.3860, 100.429, 5.5939), "D3SMC": (105.3567, 50.9653, 2.4885),
        "ARBFNN-C3SMC": (15.4102, 10.3421, 1.0982)},
    4: {"PID": (1054.3, 1583.8, 749.314), "D3SMC": (116.6991, 18.3527, 0.3769),
        "ARBFNN-C3SMC": (31.5485, 3.9646, 0.0067)},
}
PAPER_METRICS = ("ITAE", "IAE", "ISE")
