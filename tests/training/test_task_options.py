"""The task's numbers from the command line (``--env.*``): parsed, checked, recorded in config.json, kept on resume."""

import json

import pytest

import mjflock
from training.cli import parse
from training.core.config import config_from_json
from training.core.loop import Program
from training.demos import default_path
from training.variants import VARIANTS

TASK = ["--preset", "smoke", "--env.max-steps", "7", "--env.w-col=40"]


def test_env_options_reach_the_env_the_learner_and_config_json(tmp_path):
    cfg = parse(("maddpg",), TASK + ["--run-dir", str(tmp_path / "run")])
    assert (cfg.env.max_steps, cfg.env.w_col, cfg.env.d_arrive) == (7, 40.0, mjflock.Params().d_arrive)
    prog = Program(cfg, VARIANTS)  # nothing compiles until it runs
    assert prog.env.default_params == cfg.env and prog.learner.params == cfg.env
    record = json.loads(json.dumps(prog._record()))  # what config.json holds
    assert record["env"]["max_steps"] == 7 and record["env"]["w_col"] == 40.0
    assert config_from_json(record).env == cfg.env
    older = {k: v for k, v in record.items() if k != "env"}  # a folder from before the task was recorded
    assert config_from_json(older).env == mjflock.Params()


@pytest.mark.parametrize("args,message", [
    (["--env.max-steps", "-5"], "invalid task (the --env.* options): --env.max-steps -5: max_steps must be at least 1."),
    (["--env.th-col", "-1", "--env.w-col", "3"], "--env.th-col -1.0: thresholds must be >= 0."),
])
def test_a_bad_env_value_gets_one_sentence_naming_its_option(args, message):
    with pytest.raises(SystemExit) as e:
        parse(("pwd",), args)
    assert message in str(e.value) and str(e.value).count("error") == 1
    assert "--env.w-col" not in str(e.value)  # a value it accepts is not blamed


def test_the_arena_refusing_the_task_names_the_options(tmp_path):
    cfg = parse(("maddpg",), ["--preset", "smoke", "--env.accel-max", "1000", "--run-dir", str(tmp_path)])
    with pytest.raises(mjflock.ArenaError, match=r"motors .* \(with --env.accel-max 1000.0: the arena refuses"):
        Program(cfg, VARIANTS)


def test_resume_refuses_another_task_naming_the_field_and_takes_the_same_one(tmp_path, capsys):
    run_dir = tmp_path / "run"
    saved = parse(("maddpg",), TASK + ["--run-dir", str(run_dir)])
    run_dir.mkdir()
    (run_dir / "config.json").write_text(json.dumps(Program(saved, VARIANTS)._record()))
    with pytest.raises(SystemExit, match=r"--env.max-steps 9 differs from the env.max_steps = 7 this run was trained "
                                         r"with .*drop --env.max-steps, or train a new run"):
        parse(("maddpg",), ["--resume", "--run-dir", str(run_dir), "--env.max-steps", "9"])
    with pytest.raises(SystemExit, match="--env.w-col 80.0 differs from the env.w_col = 40.0"):
        parse(("maddpg",), ["--resume", "--run-dir", str(run_dir), "--env.w-col", "80"])
    capsys.readouterr()
    cfg = parse(("maddpg",), ["--resume", "--run-dir", str(run_dir), "--env.max-steps=7"])
    assert cfg.env == saved.env and "ignoring" not in capsys.readouterr().err
    cfg = parse(("maddpg",), ["--resume", "--run-dir", str(run_dir)])  # no --env.*: the run's task
    assert cfg.env == saved.env


def test_demonstrations_of_another_task_get_a_file_of_their_own(env):
    paper = default_path(env.arena, "standard", 3000, 0, mjflock.Params())
    assert paper == default_path(env.arena, "standard", 3000, 0)  # the paper's task: the names files always had
    other = default_path(env.arena, "standard", 3000, 0, mjflock.Params(max_steps=7))
    assert other != paper and other.name.startswith(paper.stem + "-t")
    assert other != default_path(env.arena, "standard", 3000, 0, mjflock.Params(max_steps=8))


def test_the_demonstrations_command_takes_the_same_options():
    import tyro

    from training import demos

    args = tyro.cli(demos.Args, args=["--env.max-steps", "7"])
    assert args.env == mjflock.Params(max_steps=7)
