"""Neural models of VPA, one per module; build them through ``vpa.models.registry``.

``cigan`` (Causal InfoGAN and C3IGAN), ``inverse`` (inverse dynamics on o' - o),
``classifier`` (transition feasibility), ``vae`` (image embedding for batch RL), ``qnet``
(fitted Q-iteration); ``common`` holds the shared blocks and config plumbing.
"""
