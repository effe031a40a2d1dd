"""Learning over the skills: a high-level policy whose actions are SkillEnv's skill ids."""
