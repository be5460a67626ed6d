"""Segment -> a priori skill, with a scikit-learn decision tree (paper: C_i from (phi, psi, u(dX), C_{i-1}, object)).

The training table (`skill_examples.csv`, shipped beside this module) is made from the definitions of the paper's
a priori skills (its figure of skills), written as rules over the segment features in `SKILL_RULES` below and
expanded over every value of the features a rule does not constrain ("*"); `write_training_table` regenerates
the file, and a test checks the shipped file is exactly that. The tree therefore learns the definitions, including
which features do not matter for a skill, and its cross-validated accuracy says how consistent the rules are.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SKILLS = ("approach", "grasp", "transport", "retract", "scoop", "unscoop", "guarded_move", "visual_servoing",
          "move_with_contact", "move_to_contact")
PREVIOUS = ("none",) + SKILLS
OBJECT_CLASSES = ("container", "tool")
FEATURES = ("phi", "psi", "u_dx", "u_dy", "filled_start", "state_change", "previous", "object_class")
TABLE_PATH = Path(__file__).with_name("skill_examples.csv")
ANY = "*"
CV_FOLDS = 4  # the rarest skills have 4 example rows
TREE_SEED = 0

#: (skill, {feature: value | tuple of values | ANY}); unnamed features are ANY. Read as "a segment is <skill> when".
SKILL_RULES: tuple[tuple[str, dict], ...] = (
    # moving towards an object, nothing in contact, the tool's state unchanged; empty-handed or empty tool
    ("approach", {"psi": 0, "u_dx": 0, "filled_start": 0, "state_change": 0, "previous": ("none", "retract", "unscoop"),
                  "object_class": "container"}),
    # the hand closes on a tool it has reached
    ("grasp", {"phi": 1, "psi": 1, "u_dx": 0, "filled_start": 0, "state_change": 0,
               "previous": ("approach", "visual_servoing"), "object_class": "tool"}),
    # carrying what the tool holds towards the goal object, no contact
    ("transport", {"phi": 1, "psi": 0, "u_dx": 0, "filled_start": 1, "state_change": 0,
                   "previous": ("retract", "grasp"), "object_class": "container"}),
    # moving away from the object just interacted with
    ("retract", {"psi": 0, "u_dx": 1, "state_change": 0,
                 "previous": ("scoop", "unscoop", "grasp", "move_with_contact", "move_to_contact", "guarded_move")}),
    # in the media with the tool, which comes out filled
    ("scoop", {"phi": 1, "psi": 1, "filled_start": 0, "state_change": 1,
               "previous": ("approach", "move_to_contact", "guarded_move"), "object_class": "container"}),
    # the filled tool empties into the goal object
    ("unscoop", {"phi": 1, "filled_start": 1, "state_change": 1, "previous": ("transport", "approach", "move_to_contact",
                                                                             "guarded_move"),
                 "object_class": "container"}),
    # lowering towards contact after a transport, guarded by force
    ("guarded_move", {"phi": 1, "psi": 0, "u_dx": 0, "u_dy": 0, "state_change": 0,
                      "previous": ("transport", "approach", "move_to_contact")}),
    # the empty hand homes in on a tool it sees
    ("visual_servoing", {"phi": 0, "psi": 0, "u_dx": 0, "filled_start": 0, "state_change": 0,
                         "previous": ("none", "approach"), "object_class": "tool"}),
    # sliding along a surface in contact, nothing taken
    ("move_with_contact", {"phi": 1, "psi": 1, "u_dx": 1, "state_change": 0, "previous": ("move_to_contact", "approach"),
                           "object_class": "container"}),
    # closing in until contact, nothing taken
    ("move_to_contact", {"phi": 1, "psi": 1, "u_dx": 0, "u_dy": 0, "state_change": 0,
                         "previous": ("approach", "guarded_move", "transport"), "object_class": "container"}),
)

DOMAINS = {"phi": (0, 1), "psi": (0, 1), "u_dx": (0, 1), "u_dy": (0, 1), "filled_start": (0, 1),
           "state_change": (0, 1), "previous": PREVIOUS, "object_class": OBJECT_CLASSES}

#: C_i -> C_{i+1} pairs that need a transition skill between them, and which
TRANSITIONS = {
    ("scoop", "transport"): "retract",
    ("unscoop", "scoop"): "approach",
    ("transport", "scoop"): "approach",
    ("approach", "transport"): "grasp",
    ("retract", "scoop"): "approach",
}


def expand_rules() -> list[dict]:
    """Every row the rules define (don't-care features expanded over their domains)."""
    rows = []
    for skill, rule in SKILL_RULES:
        values = []
        for feat in FEATURES:
            v = rule.get(feat, ANY)
            values.append(DOMAINS[feat] if v == ANY else (v if isinstance(v, tuple) else (v,)))
        for combo in itertools.product(*values):
            rows.append({**dict(zip(FEATURES, combo)), "skill": skill})
    return rows


def write_training_table(path: Path = TABLE_PATH) -> None:
    import pandas as pd

    pd.DataFrame(expand_rules()).to_csv(path, index=False)


def encode(row: dict) -> list[int]:
    """A feature row as numbers for the tree (categories by their index)."""
    return [int(row["phi"]), int(row["psi"]), int(row["u_dx"]), int(row["u_dy"]), int(row["filled_start"]),
            int(row["state_change"]), PREVIOUS.index(row["previous"]), OBJECT_CLASSES.index(row["object_class"])]


@dataclass
class SkillClassifier:
    tree: object
    cv_accuracy: float
    cv_std: float
    n_examples: int

    @staticmethod
    def train(path: Path = TABLE_PATH) -> SkillClassifier:
        import pandas as pd
        from sklearn.model_selection import StratifiedKFold, cross_val_score
        from sklearn.tree import DecisionTreeClassifier

        table = pd.read_csv(path)
        x = np.array([encode(r) for r in table.to_dict("records")])
        y = table["skill"].to_numpy()
        tree = DecisionTreeClassifier(random_state=TREE_SEED)
        folds = StratifiedKFold(n_splits=CV_FOLDS, shuffle=True, random_state=TREE_SEED)
        scores = cross_val_score(tree, x, y, cv=folds)
        tree.fit(x, y)
        return SkillClassifier(tree, float(scores.mean()), float(scores.std()), len(y))

    def predict(self, row: dict) -> str:
        return str(self.tree.predict(np.array([encode(row)]))[0])

    def save(self, path: Path) -> None:
        import joblib

        joblib.dump({"tree": self.tree, "cv_accuracy": self.cv_accuracy, "cv_std": self.cv_std,
                     "n_examples": self.n_examples, "features": FEATURES, "skills": SKILLS}, path)

    @staticmethod
    def load(path: Path) -> SkillClassifier:
        import joblib

        d = joblib.load(path)
        if tuple(d.get("features", ())) != FEATURES:
            raise ValueError(f"{path}: classifier was trained on features {d.get('features')}, this version uses {FEATURES}")
        return SkillClassifier(d["tree"], d["cv_accuracy"], d["cv_std"], d["n_examples"])

    def describe(self) -> str:
        from sklearn.tree import export_text

        return export_text(self.tree, feature_names=list(FEATURES))


def insert_transitions(skills: list[str]) -> list[tuple[str, bool]]:
    """The sequence with transition skills added where a pair needs one; (skill, is_transition)."""
    out: list[tuple[str, bool]] = []
    for i, s in enumerate(skills):
        if i and (skills[i - 1], s) in TRANSITIONS:
            out.append((TRANSITIONS[(skills[i - 1], s)], True))
        out.append((s, False))
    return out
