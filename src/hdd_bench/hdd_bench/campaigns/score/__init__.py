"""Scoring: controller sets run on a versioned scoring suite (:mod:`hdd_bench.plans.score_suite`),
each given its scorecard (:mod:`hdd_bench.campaigns.score.card`), through the population's
executor with the metrics computed in the loop (:mod:`hdd_bench.campaigns.score.engine`).

``plan`` builds a set's runs (the nominal drive's design given to every drawn drive, the FxLMS
trained on each), ``margins`` its stability margins, ``cost`` its time per sample and the graph
modes, ``card`` the scorecard from the results (pure), ``engine`` all of it for ``hdd-bench score``.
"""
