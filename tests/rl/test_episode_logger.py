"""`EpisodeLogger`: per-episode curves and each contact's trace of the steps before it."""

from redsdf.rl.callbacks import TRACE_STEPS, EpisodeLogger


def feed(logger: EpisodeLogger, distances: list[float], contact_at_end: bool) -> None:
    """One episode of steps with the given exact distances; the last one ends it (with a contact or not)."""
    for i, distance in enumerate(distances):
        last = i == len(distances) - 1
        info = {"exact_distance": distance, "closest_pair": ("panda_link5", "table"),
                "contact": last and contact_at_end, "margin_violation": distance < 0.04,
                "atacom_max_violation": 0.0, "atacom_bounds_violated": i % 7 == 0,
                "shield_backup": i % 5 == 0}
        logger.locals = {"infos": [info], "dones": [last], "rewards": [1.0]}
        logger.num_timesteps += 1
        logger._on_step()


def test_contact_events_keep_the_episode_steps_before_the_contact():
    logger = EpisodeLogger(total_steps=100, desc="test", progress=False)
    logger._on_training_start()
    first = [0.5 - 0.02 * i for i in range(24)] + [0.0]
    feed(logger, first, contact_at_end=True)
    feed(logger, [0.3, 0.2, 0.0], contact_at_end=True)
    feed(logger, [0.3, 0.2], contact_at_end=False)
    logger.close()

    assert logger.curves["length"] == [25, 3, 2] and logger.curves["contacts"] == [1, 1, 0]
    assert logger.contacts == 2 and len(logger.contact_events) == 2
    assert logger.shield_steps == 5 + 1 + 1  # steps 0, 5, ..., 20 of the first episode, step 0 of the others
    long, short = logger.contact_events
    assert long["env_step"] == 25 and long["episode"] == 0 and long["pair"] == ["panda_link5", "table"]
    assert len(long["trace"]) == TRACE_STEPS
    assert [step[0] for step in long["trace"]] == first[-TRACE_STEPS:]  # the last steps, the contact's last
    assert long["trace"][-1] == [0.0, "table", 0.0, False]
    assert long["steps_since_atacom_bounds_violated"] == 24 - 21  # the last over-limit step was the 22nd
    assert [step[0] for step in short["trace"]] == [0.3, 0.2, 0.0]  # the previous episode's steps are not kept
    assert short["steps_since_atacom_bounds_violated"] == 2
