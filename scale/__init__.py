"""pdgs-batch and the replicated pdgs-serve on Ray: many avatars, videos and live sessions past one
machine (docs/scale.md). Ray is an optional extra (pip install .[scale]); nothing here imports it at
module level."""
