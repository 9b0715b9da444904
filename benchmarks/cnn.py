"""The frozen ImageNet CNN prepared for inference against the network as its package builds it, side by side.

    python benchmarks/cnn.py [--variant efficientnet-lite2] [--height 480 --width 854] [--crops 7] [--repeats 7]

One tracked frame's work for the semantic recipe: the frame's feature maps at strides 8, 16 and 32
(`EfficientNetLite.feature_maps`) and the pooled embedding of ``--crops`` box crops at the variant's resolution
(`EfficientNetLite.embed`). The reference is ``efficientnet_lite_pytorch``'s network with the same weights and the
same channels-last input, unfused (BatchNorm after each convolution, padded copies for "SAME", ReLU6 out of place);
the prepared one is `airobject_pyg.features.cnn.fuse_for_inference`'s. The two run in turn, ``--repeats`` times, on
random inputs. Printed: the median milliseconds of each, their ratio, and the largest difference of their outputs
relative to the outputs' largest magnitude.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from airobject_pyg.features.cnn import EfficientNetLite, load_network


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", default="efficientnet-lite2")
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--width", type=int, default=854)
    parser.add_argument("--crops", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    torch.manual_seed(0)
    fused = EfficientNetLite(args.variant)
    reference = EfficientNetLite(args.variant)
    # the same class with the package's unfused network, so both run the same feature_maps and embed code
    reference.net = load_network(fused.variant, fused.weights).to(memory_format=torch.channels_last)
    frame = torch.randn(1, 3, args.height, args.width).contiguous(memory_format=torch.channels_last)
    crops = torch.randn(args.crops, 3, fused.input_size, fused.input_size).contiguous(memory_format=torch.channels_last)

    def run(cnn: EfficientNetLite) -> list[torch.Tensor]:
        maps = cnn.feature_maps(frame, [8, 16, 32])
        return [*maps.values(), cnn.embed(crops)]

    errors = [(a - b).abs().max().item() / b.abs().max().item() for a, b in zip(run(fused), run(reference))]
    times: dict[str, list[float]] = {"unfused": [], "fused": []}
    for _ in range(args.repeats):
        for name, cnn in (("unfused", reference), ("fused", fused)):
            start = time.perf_counter()
            run(cnn)
            times[name].append(time.perf_counter() - start)
    base, fast = (statistics.median(times[k]) * 1000 for k in ("unfused", "fused"))
    print(
        f"{args.variant}, a {args.height}x{args.width} frame's maps (strides 8, 16, 32) and {args.crops} crops of "
        f"{fused.input_size}x{fused.input_size}, median of {args.repeats}, {torch.get_num_threads()} threads:"
    )
    print(f"  unfused {base:7.1f} ms   fused {fast:7.1f} ms   speed-up {base / fast:.2f}x")
    print(f"  largest difference of the outputs, relative to their largest magnitude: {max(errors):.1e}")


if __name__ == "__main__":
    main()
