"""The evaluation's own methods (each registered through the entry-point group
``pupil_gazecorr.evaluation_methods``, like any other area's): the paper's references
(:mod:`.baselines`), the simulated error floor (:mod:`.oracle`) and the plugin's CorNN
pipeline (:mod:`.cornn`)."""
