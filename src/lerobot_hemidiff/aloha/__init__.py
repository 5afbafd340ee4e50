"""LeRobot's ALOHA simulation (gym-aloha) beside the project's own suite: the tasks and their env as lerobot-eval
builds it (`tasks`), scripted experts for them (`scripted`). Recording demonstrations:
`lerobot_hemidiff.workflows.aloha_demos`."""
