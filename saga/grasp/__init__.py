"""Stage 1 of SAGA: whole-body grasp generation (WholeGrasp-VAE, GraspPose-Opt, grasp data)."""
