"""The paper's 7-item Likert questionnaire (1 = strongly disagree, 4 = neutral, 7 = strongly agree),
asked after trial 4 of every condition x task."""

from __future__ import annotations

from ilsa.exceptions import ConfigError

LIKERT_ITEMS: tuple[str, ...] = (
    "feel_in_control",
    "low_mental_effort",
    "intuitiveness",
    "ease_of_task_completion",
    "smooth_motions",
    "precise_motions",
    "no_errors",
)
"""Item keys, in the paper's order (§IV-C-2)."""

LIKERT_PROMPTS: dict[str, str] = {
    "feel_in_control": "I felt in control of the robot.",
    "low_mental_effort": "Controlling the robot took little mental effort.",
    "intuitiveness": "Controlling the robot was intuitive.",
    "ease_of_task_completion": "The task was easy to complete.",
    "smooth_motions": "The robot's motions were smooth.",
    "precise_motions": "The robot's motions were precise.",
    "no_errors": "The robot made no errors.",
}
LIKERT_MIN, LIKERT_MAX = 1, 7


def parse_likert(item: str, raw: object) -> int:
    """Validate one answer: an integer 1..7, or its ASCII digits with surrounding whitespace
    (" 5 "); raises ConfigError."""
    if item not in LIKERT_ITEMS:
        raise ConfigError(f"unknown Likert item {item!r}; valid: {', '.join(LIKERT_ITEMS)}")
    text = str(raw).strip()
    if not (text.isascii() and text.isdigit()):  # not "+3", "٣" or full-width "３", which int() reads
        raise ConfigError(f"Likert answer {text!r} for {item} is not an integer; allowed: 1..7")
    value = int(text)
    if not LIKERT_MIN <= value <= LIKERT_MAX:
        raise ConfigError(f"Likert answer {value} for {item} is out of range; allowed: 1..7")
    return value
