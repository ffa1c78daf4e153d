"""PyTorch reference timing for the paper's LSTM, to set beside `catheter bench`.

The network is the paper's: nn.LSTM(3, 64, num_layers=2, batch_first=True, dropout=0.2) and
nn.Linear(64, 2) on windows of 10 steps. Training is a plain loop over pre-shuffled windows
(batch 128, Adam lr 1e-3, MSE over all 10 outputs), the loop `catheter train lstm` runs; the
timing does not depend on the values, so the windows are seeded random numbers of the shape of
the default train set (about 27k training windows). Inference is one window at batch 1 in eval
mode without autograd.

    python3 -m venv /tmp/torchenv && /tmp/torchenv/bin/pip install torch numpy
    /tmp/torchenv/bin/python tools/pytorch_lstm_bench.py [--threads 2] [--epochs 3] [--json]

`catheter bench --pytorch /tmp/torchenv/bin/python` runs it right after its own LSTM figures.

Prints ms per training batch of 128 (the median epoch) and us per batch-1 window (the median
of 2000 calls).
"""

import argparse
import json
import statistics
import time

import torch
from torch import nn


class Net(nn.Module):
    def __init__(self):
        super().__init__()
        self.lstm = nn.LSTM(3, 64, num_layers=2, batch_first=True, dropout=0.2)
        self.fc = nn.Linear(64, 2)

    def forward(self, x):
        h, _ = self.lstm(x)
        return self.fc(h)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--windows", type=int, default=27136)
    ap.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)
    x = torch.rand(args.windows, 10, 3)
    y = torch.rand(args.windows, 10, 2)
    net = Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = nn.MSELoss()
    per_batch_ms = []
    for epoch in range(args.epochs):
        net.train()
        order = torch.randperm(args.windows)
        batches = 0
        t0 = time.perf_counter()
        for i in range(0, args.windows - 127, 128):
            idx = order[i : i + 128]
            opt.zero_grad()
            loss = loss_fn(net(x[idx]), y[idx])
            loss.backward()
            opt.step()
            batches += 1
        ms = (time.perf_counter() - t0) * 1e3 / batches
        per_batch_ms.append(ms)
        print(f"epoch {epoch + 1}: {batches} batches, {ms:.2f} ms per batch of 128")
    net.eval()
    w = torch.rand(1, 10, 3)
    times = []
    with torch.no_grad():
        for _ in range(200):
            net(w)
        for _ in range(2000):
            t0 = time.perf_counter()
            net(w)
            times.append((time.perf_counter() - t0) * 1e6)
    train_ms, window_us = statistics.median(per_batch_ms), statistics.median(times)
    print(
        f"pytorch {torch.__version__}, {args.threads} threads: training {train_ms:.2f} ms "
        f"per batch of 128 (median epoch), window batch 1 {window_us:.1f} us (median)"
    )
    if args.json:
        print(json.dumps({"torch": torch.__version__, "threads": args.threads,
                          "train_batch128_ms": train_ms, "window_batch1_us": window_us}))


if __name__ == "__main__":
    main()
