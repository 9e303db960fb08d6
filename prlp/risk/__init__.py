"""Risk-level identification (paper section 2.3): clustering, naming, SVMs, evaluation.

Modules: :mod:`~prlp.risk.embedding` (KPCA / spectral embeddings, exact and approximate),
:mod:`~prlp.risk.clustering` (RiskClusterer), :mod:`~prlp.risk.selection` (K sweep, selection
rule), :mod:`~prlp.risk.naming` (level names, alignment), :mod:`~prlp.risk.levels` (the
``prlp risk cluster`` step),
:mod:`~prlp.risk.classifier` (SVMs, Platt, skops I/O), :mod:`~prlp.risk.fast_svm` (exact numpy
SVM evaluators, voting, coupling), :mod:`~prlp.risk.training` (Tables II/III study),
:mod:`~prlp.risk.kernel_study` (its speed measurement), :mod:`~prlp.risk.evaluation` (end-to-end
folds), :mod:`~prlp.risk.pairs` (their pooled pairs → metrics), :mod:`~prlp.risk.scores` (scores).
"""
