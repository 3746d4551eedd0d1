"""The shipped HIL fixtures, package data of flapinv (:func:`flapinv.resources.fixtures_dir`)."""
