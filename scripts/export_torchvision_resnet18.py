#!/usr/bin/python3
"""Writes a torchvision ResNet-18 state dict in a form d3vo imports (--set train.encoder_weights=FILE).

torch.save of a model's state_dict() stores an OrderedDict, which libtorch's pickle reader cannot
load; this script stores a plain dict of tensors instead. Run it with Debian's python3 and its
python3-torch / python3-torchvision packages (apt-get install python3-torchvision):

  /usr/bin/python3 scripts/export_torchvision_resnet18.py --out resnet18.pt                 # seeded, untrained
  /usr/bin/python3 scripts/export_torchvision_resnet18.py --weights resnet18-f37072fd.pth --out resnet18.pt

--features FILE also writes the encoder features (relu(bn1(conv1)), layer1..layer4, eval mode) of a
seeded input, which the tests compare with d3vo's encoder.
"""
import argparse

import torch
import torchvision


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="plain-dict state dict to write")
    parser.add_argument("--weights", help="a torchvision resnet18 .pth state dict to convert (default: seeded init)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the initialization and the BN statistics")
    parser.add_argument("--features", help="also write the encoder features of a seeded input here")
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    model = torchvision.models.resnet18()
    if args.weights:
        model.load_state_dict(torch.load(args.weights, map_location="cpu"))
    else:
        # Non-trivial batch-norm statistics, so that a comparison in eval mode tests them too.
        with torch.no_grad():
            for module in model.modules():
                if isinstance(module, torch.nn.BatchNorm2d):
                    module.running_mean.uniform_(-0.2, 0.2)
                    module.running_var.uniform_(0.5, 2.0)
                    module.weight.uniform_(0.5, 1.5)
                    module.bias.uniform_(-0.1, 0.1)
    state = {name: tensor.detach().clone() for name, tensor in model.state_dict().items()}
    torch.save(state, args.out)

    if args.features:
        model.eval()
        generator = torch.Generator().manual_seed(args.seed + 1)
        x = torch.rand(2, 3, 64, 96, generator=generator) * 2 - 1
        with torch.no_grad():
            f0 = model.relu(model.bn1(model.conv1(x)))
            f1 = model.layer1(model.maxpool(f0))
            f2 = model.layer2(f1)
            f3 = model.layer3(f2)
            f4 = model.layer4(f3)
        torch.save({"input": x, "f0": f0, "f1": f1, "f2": f2, "f3": f3, "f4": f4}, args.features)


if __name__ == "__main__":
    main()
