"""FORGE's model card (templates/forge_modelcard_template.md): what the checkpoint is, which stage,
which data and tools, how to run it; filled with LeRobot's own card context (training budget,
dataset) where it is known. Written by save_pretrained, and by LeRobot's push_model_to_hub."""

from __future__ import annotations

from pathlib import Path

from .citation import BIBTEX, PAPER_URL
from .configuration_forge import ForgeConfig
from .spec import TOOLS, UNSEEN_TOOLS, task_description

VARIANTS = {"fm": "System 1 alone, told the initial hitting and target points (the paper's FM baseline)",
            "gt_keypoints": "System 1 on pre-extracted keypoint trajectories (Tab. 2's oracle)",
            "atm": "an ATM-style track predictor on the 5 tool points, no hitting or target point",
            "fm_affordance": "System 1 with a per-tool affordance image (Tab. 2)"}


def trained_tools(meta) -> list[str]:
    """The benchmark's tools whose task strings the training dataset holds (none for another dataset)."""
    if meta is None:
        return []
    tasks = {str(t) for t in meta.tasks.index}
    return [t for t in TOOLS if task_description(t) in tasks]


def forge_model_card(config: ForgeConfig, dataset_repo_id, license, tags, cfg=None, dataset_meta=None,
                     policy_path: str | None = None):
    from huggingface_hub import ModelCard, ModelCardData
    from lerobot.policies.pretrained import _build_card_context

    meta = dataset_meta
    repo = dataset_repo_id or (meta.repo_id if meta is not None else None)
    context = _build_card_context(cfg, meta, config.input_features, config.output_features)
    if context["dataset"] is not None and meta is not None and getattr(meta, "root", None) is not None:
        context["dataset"]["root"] = str(meta.root)
    tools = trained_tools(meta)
    unseen = [t for t in UNSEEN_TOOLS if t not in tools]
    split = None
    if tools and config.stage == "actions":
        split = f"seen tools; evaluate on the unseen {', '.join(unseen)}" if unseen else "all tools"
    elif tools:
        split = "action-free keypoints of every tool" if len(tools) == len(TOOLS) else "action-free keypoints"
    stage = config.stage
    card_data = ModelCardData(license=license or "apache-2.0", library_name="lerobot", pipeline_tag="robotics",
                              tags=sorted(set(tags or []) | {"robotics", "lerobot", "forge", "tool-use"}),
                              model_name="forge", datasets=repo)
    template = (Path(__file__).parent / "templates" / "forge_modelcard_template.md").read_text()
    return ModelCard.from_template(
        card_data, template_str=template, **context, stage=stage, variant=config.variant,
        stage_name="stage 1: System 2, keypoint trajectories" if stage == "keypoints" else
        "stage 2: System 1, actions", variant_text=VARIANTS.get(config.variant, ""),
        has_system2=config.has_system2, condition_current_keypoints=config.condition_current_keypoints,
        uses_env_state=config.uses_env_state, keypoint_coords=config.keypoint_coords,
        keypoint_motion_scale=(f"{config.keypoint_motion_scale:.4f}" if config.keypoint_motion_scale else None),
        image_size=list(config.image_size), n_obs_steps=config.n_obs_steps, horizon=config.horizon,
        n_action_steps=config.n_action_steps, license=license or "apache-2.0", tools=tools, split=split,
        policy_repo_id=getattr(config, "repo_id", None),
        policy_path=getattr(config, "repo_id", None) or policy_path or "<pretrained_model folder>",
        citation=BIBTEX, paper_url=PAPER_URL)
