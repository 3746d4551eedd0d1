"""The shipped training configs, package data of flapinv (:data:`flapinv.resources.CONFIGS`)."""
