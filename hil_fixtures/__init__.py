"""The shipped HIL fixtures, package data of flapinv (:data:`flapinv.resources.FIXTURES`)."""
