"""What ``fracimp check`` reports: one :class:`Finding` per rule and subject, grouped per FMU.

A finding names the rule (``static.fmpy-validate``, ``dynamic.state``, ...), the subject (a variable, an
FMI call or a capability flag) and what was seen. Outcomes: ``pass``, ``fail``, ``warn`` (worth a look,
not a failure) and ``skip`` (the rule does not apply, e.g. a capability the FMU does not advertise).
"""

from dataclasses import asdict, dataclass, field

__all__ = ["OUTCOMES", "Finding", "FmuReport"]

OUTCOMES = ("pass", "fail", "warn", "skip")


@dataclass
class Finding:
    """One result of one rule.

    Attributes
    ----------
    rule : str
        ``static.<name>``, ``dynamic.<name>`` or ``crosscheck``.
    subject : str
        What the rule looked at: a variable, an FMI call, a capability flag, a file.
    outcome : str
        One of :data:`OUTCOMES`.
    message : str
        What was seen (for a failure: enough to act on without rerunning).
    seconds : float
        Wall time of the check that produced it (0 for findings of a shared run).
    """

    rule: str
    subject: str
    outcome: str
    message: str
    seconds: float = 0.0

    def __post_init__(self):
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome = {self.outcome!r} must be one of {', '.join(OUTCOMES)}")

    def to_dict(self):
        return asdict(self)


@dataclass
class FmuReport:
    """The findings for one FMU file."""

    path: str
    model: str = ""
    findings: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def failed(self):
        """The failing findings."""
        return [f for f in self.findings if f.outcome == "fail"]

    @property
    def passed(self):
        """True when no finding failed."""
        return not self.failed

    def counts(self):
        """``{outcome: number of findings}`` for every outcome."""
        return {o: sum(f.outcome == o for f in self.findings) for o in OUTCOMES}

    def find(self, rule, subject=None, outcome=None):
        """The findings of ``rule`` (a full name, or a prefix ending in ``.``), optionally by subject/outcome."""
        return [f for f in self.findings
                if (f.rule == rule or (rule.endswith(".") and f.rule.startswith(rule)))
                and (subject is None or f.subject == subject) and (outcome is None or f.outcome == outcome)]

    def to_dict(self):
        return {"path": self.path, "model": self.model, "passed": self.passed, "seconds": self.seconds,
                "counts": self.counts(), "findings": [f.to_dict() for f in self.findings]}
