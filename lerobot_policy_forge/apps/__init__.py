"""The user-facing programs around the policy: forge-demo (the README's demo), forge-visualize (a
policy's rollouts with its plans drawn), forge-dataset-viz (a dataset's keypoints on its video) and
the figures in docs/ (`python -m lerobot_policy_forge.apps.figures`)."""
