"""The paper's evaluation (Sec. 5), reproduced with the project's own simulation.

One module per study, each with pure functions of a config that compute it and a plot; its
``gazelayer evaluate <study>`` command line is in :mod:`gazelayer.cli.studies` (nothing here
imports :mod:`gazelayer.cli`):

* :mod:`.diffraction` -- diffraction-limited view volume (Sec. 5.1, Fig. 7);
* :mod:`.contrast` -- relative contrast of sine gratings and the derived mode thresholds
  (Sec. 5.2, Fig. 8);
* :mod:`.quality` -- image quality per architecture (Sec. 5.3, Table 1; :mod:`.paper_table1` the
  paper's values); :mod:`.pictures` -- Fig. 9's picture sheet and Fig. 10's offset curves;
* :mod:`.resolution` -- PSNR versus the front layer's resolution (Sec. 5.4, Fig. 11);
* :mod:`.runtime` -- ms per decomposition iteration (Sec. 5.7, Fig. 14);
* :mod:`.init_order` -- decomposition order of the initialisation (Sec. 5.6, Fig. 13);
* :mod:`.setup` -- the compared displays by name, study sizes, JSON-able display specs;
* :mod:`.sweep` -- runs a study's grid of independent cases in a local process pool or on a Dask
  cluster, with a per-case cache on disk;
* :mod:`.report` -- every study at a quick or full size into ``report.md`` / ``report.html``
  (:mod:`.names`: the studies' names and titles, without torch).

This package imports nothing heavy itself; import the study modules you need.
"""
