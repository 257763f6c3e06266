"""coupled_ds_ros: coupled position/orientation DS for grasping (Gao, Li, Xiao 2021)."""
