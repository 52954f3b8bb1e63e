"""Shape estimators: from one partial cloud to a union of DSQs.

:mod:`~dsq.estimate.recognition` (segmentation + SDSFN, the method), the baselines
:mod:`~dsq.estimate.optimisation` (gradient descent on the visible points) and
:mod:`~dsq.estimate.icp` (multi-start ICP against a primitive library), and the
visibility-consistent refinement (:mod:`~dsq.estimate.visibility`) with its bent-tube
alternatives (:mod:`~dsq.estimate.hypotheses`) and the support plane an object rests on
(:mod:`~dsq.estimate.table`, evidence for the refinement). :mod:`~dsq.estimate.methods` holds the
estimator of every ``estimate`` method of the registry (:mod:`dsq.methods`) and the per-cloud
context they share; stage ``evaluate`` scores them, the grasp trials and the command line use
them.
"""
