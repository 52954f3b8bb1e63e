"""Stage ``report``: REPORT.md, reports/metrics.json and reports/figures/ from the results
files of the other stages, never their code (tests/test_floors.py).

Modules: ``reporting`` (the stage driver and REPORT.md), ``thesis`` (the thesis's figures,
references/thesis.yaml), ``eval_figures`` (the evaluation's IoU bars and galleries),
``grasp_figures`` (the trials' success bars and one trial's figure), ``grasp_report`` (the
trials' REPORT.md section), ``clear_table_report`` (the clear-the-table section) and ``ood``
(the out-of-distribution tables and the ablation).
"""
