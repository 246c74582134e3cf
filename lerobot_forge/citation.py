"""The paper, cited one way everywhere (README, model and dataset cards)."""

from .spec import PAPER_URL

PAPER_TITLE = "FORGE: Towards Functional Tool-Use Generalization via Keypoint Trajectory Reasoning"
AUTHORS = ["Chuhao Zhou", "Liquan Wang", "Shuxin Cao", "Xiangyu Chen", "Yuxuan Hu", "Boyu Ma", "Animesh Garg",
           "Jianfei Yang"]
BIBTEX = f"""@misc{{zhou2026forge,
  title  = {{{{{PAPER_TITLE}}}}},
  author = {{{' and '.join(AUTHORS)}}},
  year   = {{2026}},
  url    = {{{PAPER_URL}}}
}}"""
