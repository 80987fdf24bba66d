# qdslam default configuration: every key at its default (the paper's Table I).
