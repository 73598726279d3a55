"""The Gaussian groups of an avatar, one id each, shared by the trainer (pdgs.trainer.avatar), the
bundle's binding.npz, the player's posing and the WGSL deform stage (shaders/deform.wgsl spells
them `GROUP_<NAME>`; tests/core/test_groups.py checks the two agree)."""

STATIC = 0  # torso and background: camera coordinates, never move
RIGID = 1   # hair, ears, back of the head: head coordinates, follow the rigid head pose
FACE = 2    # bound to three proxy-mesh vertices: head pose plus the vertices' motion

GROUPS = {"STATIC": STATIC, "RIGID": RIGID, "FACE": FACE}
