"""The batched-seed SAC engine: N seeds of one env in one process, stacked nets.

``nets`` (stacked MLPs, one ``baddbmm`` a layer), ``sac`` (the update), ``buffer`` (one
replay buffer a seed), ``snapshot`` (safetensors + npz + JSON), ``precision`` (bf16 or
fp32), ``runner`` (the protocol loop), ``policy`` (a run folder's deterministic policy).
See docs/benchmark.md, "Engines".
"""
