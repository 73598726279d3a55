"""When the lids count as closed: one threshold on a dataset's blink track (`face/blink.npy`,
float32 [T] in [0, 1], 0 open, 1 closed; docs/dataset-format.md), shared by the trainer's
closed-eye draws (loss.blink_frame_weight) and the evaluation's closed-lid eyes PSNR."""

BLINK_CLOSED = 0.5  # the blink track's value from which a frame's lids count as closed
