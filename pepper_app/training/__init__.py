"""Training code: the scripts that fit the affect models and pre-train the embedded GPT.

They sit above the libraries they train (and may read the simulator), and are run by
the CLI verbs `pepper-app affect train`, `pepper-app affect fusion` and
`pepper-app policy pretrain`.
"""
