"""Experimental modal analysis from input/output records: FRFs, model-order sweeps, stable poles.

* ``frf`` — H1 and H2 estimates with coherence, by Welch averaging or over the periods of a
  multisine, for several outputs at once.
* ``lscf`` — the least-squares complex-frequency (LSCF) common-denominator estimator, swept over
  model order, and least-squares frequency-domain (LSFD) residues for given poles.
* ``era`` — the eigensystem realization algorithm on the impulse response, swept over order.
* ``stabilization`` — the stable / frequency-stable / unstable classification by order and the
  automatic choice of physical poles (clustering, with the rejection rules stated there).
* ``synth`` — many-mode structures with known modes, for tests and the benchmark.
* ``report`` — the stabilization diagram and measured-vs-synthesized FRF figures.
"""
