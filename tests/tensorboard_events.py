"""Reading back what a trainer wrote for TensorBoard (tests of both trainers)."""


def tensorboard_scalars(folder) -> dict[str, list[tuple[int, float]]]:
    """Every scalar of a TensorBoard folder: tag -> [(step, value)] in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder))
    events.Reload()
    return {tag: sorted((e.step, e.value) for e in events.Scalars(tag)) for tag in events.Tags()["scalars"]}
