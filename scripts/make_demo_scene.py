"""Writes the shipped demo scene exported_models/demo_scene/ (scene.ply, camera.json): the
synthetic head-and-shoulders of pdgs.scenes, deterministic. Usage: python scripts/make_demo_scene.py"""

from pathlib import Path

from pdgs.camera import save_camera
from pdgs.ply import write_ply
from pdgs.scenes import head_camera, synthetic_head

out = Path(__file__).resolve().parents[1] / "exported_models" / "demo_scene"
write_ply(out / "scene.ply", synthetic_head(30_000, seed=0, sh_degree=1))
save_camera(out / "camera.json", head_camera(512, background=(1.0, 1.0, 1.0)))
print(out)
