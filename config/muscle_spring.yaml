# plant.yaml overlay: the muscle pairs' spring (docs/model.md section 3), Tondu-Lopez at a
# mean pressure of 1.5 bar and a muscle length of 0.2 m (DMSP-10-200), the middle of the
# ranges the robustness benchmark draws. plant.yaml keeps the paper's model (no spring).
#   nodes:  --ros-args --params-file config/muscle_spring.yaml   (after plant.yaml)
#   bench:  python bench/bench_robustness.py --design-params config/muscle_spring.yaml
/**:
  ros__parameters:
    plant:
      muscle_stiffness_x: 38.97  # k_theta [N m/rad], both pairs alike
      muscle_stiffness_y: 38.97
