"""What the project's command-line tools run, as functions the benchmarks call too: the main job (`main_job`),
scripted demonstrations (`demos`; of LeRobot's ALOHA sim: `aloha_demos`), teleoperated recording (`record`), expert composition (`compose`), closed-loop
episodes through LeRobot's evaluation loop (`rollout`) and a checkpoint's router weights over one episode
(`router_trace`). `lerobot_hemidiff.cli` only parses arguments and calls these."""
