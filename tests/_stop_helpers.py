"""A stop request for the interrupt and resume tests (tests/test_interrupt.py,
tests/test_resume.py)."""

from tuning._checkpoint import StopFlag


class StopAfter(StopFlag):
    """A stop request that arrives at the loops' (n+1)-th budget check (as a Ctrl-C would)."""

    def __init__(self, n):
        self.n = n
        super().__init__()

    @property
    def requested(self):
        self.n -= 1
        return self.n < 0

    @requested.setter
    def requested(self, value):
        pass
