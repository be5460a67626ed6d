"""The a priori skill library and its control laws (paper eqs. 2 and 3), and the runtime that executes a learned
skill sequence on a robot env (`SkillRuntime`)."""
