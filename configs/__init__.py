"""The shipped training configs, package data of flapinv (:func:`flapinv.resources.configs_dir`)."""
