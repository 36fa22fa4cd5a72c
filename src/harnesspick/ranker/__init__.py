"""The learned ranker (ASPNet-style, issue 24): the model's input (:mod:`.view`), ONNX Runtime inference behind the
policy's :class:`~harnesspick.policy.methods.Ranker` protocol (:mod:`.onnx_ranker`) and PyTorch training
(:mod:`.train`, the optional ``[train]`` extra). The self-labelled data are made in the cell by
:mod:`harnesspick.experiments.ranker_data`."""
