"""The research machinery of delis as a library: what the scripts under ``scripts/`` call.

- :mod:`.data`      where the shared KITTI folders are (``DELIS_DATA``), the raw drive of every
                    frame and the drives that share a place (each folder's ``SOURCES.md``);
- :mod:`.prepare`   the fold-independent preparation of a scan (:class:`~.prepare.Prepared`),
                    cached under one convention (:func:`.data.cache_dir`);
- :mod:`.folds`     leave one place (drive) out, the learning curve's drawn drives;
- :mod:`.training`  the fold models (PointNet and shape trees) and their out-of-fold predictions;
- :mod:`.selection` nested choices: a fold's setting is chosen on the other folds only;
- :mod:`.metrics`   found / named / false alarms / KITTI AP from out-of-fold predictions;
- :mod:`.fold_boxes` the boxes ``delis run`` gives, with box priors fitted on the other folds;
- :mod:`.records`   the out-of-fold record (:class:`~.records.OOFRecords`, versioned, save and load);
- :mod:`.report`    markdown tables, result files under ``docs/results/`` and the README headline;
- :mod:`.recipe`    recipes: frozen dataclasses that name every setting of a run;
- :mod:`.eval_real` the leave-one-drive-out evaluation run itself;
- :mod:`.bundle`    the recipe and inputs recorded in a bundled file's own metadata.

Nothing here parses a command line; nothing here is imported by the inference path.
The delis internals it uses are imported in one place, :mod:`._lib`.
"""
