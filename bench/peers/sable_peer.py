#!/usr/bin/env python3
"""The Python PyTorch peer of mtmarl's training core, for bench/run_all.sh.

The same Sable/Oryx network (docs/models.md, 'Network': retention encoder over the agents
of a step with temporal memory, causal decoder with self- and cross-retention,
policy head, HL-Gauss Q head) and the same BC / CQL updates, written the way a
researcher would in PyTorch, timed on synthetic batches of the same shape as
the C++ train_bench. Uses Debian's python3-torch (1.13) with the same number
of threads, so the ratio ours/theirs isolates framework overhead.

--work equal (the default) does exactly the work the C++ trainer does: the
zero-initialised SwiGLU blocks are kept as parameters but not run (their
output and gradients are zero forever, so the C++ model skips them), and a BC
update has no Q head (the C++ model builds none for BC). --work full is the
earlier peer: SwiGLU run, Q head evaluated in every update. "params" counts
every parameter and "exec_params" those of the modules that run;
bench/summarize.py fails a row whose counts differ from train_bench's.

  /usr/bin/python3 bench/peers/sable_peer.py --embed 64 --batch 480 --seq 20 \
      --agents 4 --algo bc --threads 1 --iters 5

Prints one JSON line: {"algo", "embed", "params", "ms_per_update_median", ...}.
"""
import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class RMSNorm(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(dim))

    def forward(self, x):
        return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + 1e-6) * self.scale


class SwiGLU(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.gate = nn.Linear(dim, dim, bias=False)
        self.lin = nn.Linear(dim, dim, bias=False)
        self.out = nn.Linear(dim, dim, bias=False)

    def forward(self, x):
        return self.out(F.silu(self.gate(x)) * self.lin(x))


class MSR(nn.Module):
    """Multi-scale retention, chunkwise form with a per-step decay matrix."""

    def __init__(self, dim, heads, scaling):
        super().__init__()
        self.heads, self.hs = heads, dim // heads
        self.q = nn.Linear(dim, dim, bias=False)
        self.k = nn.Linear(dim, dim, bias=False)
        self.v = nn.Linear(dim, dim, bias=False)
        self.g = nn.Linear(dim, dim, bias=False)
        self.o = nn.Linear(dim, dim, bias=False)
        self.gn_scale = nn.Parameter(torch.ones(self.hs))
        self.gn_bias = nn.Parameter(torch.zeros(self.hs))
        ell = torch.linspace(math.log(1 / 32), math.log(1 / 512), heads) if heads > 1 \
            else torch.tensor([math.log(1 / 32)])
        self.register_buffer("kappa", scaling * (1 - torch.exp(ell)))

    def forward(self, xk, xq, xv, decay):  # decay: [B, H, C, C]
        b, c, d = xk.shape
        q = self.q(xq).view(b, c, self.heads, self.hs).transpose(1, 2)
        k = self.k(xk).view(b, c, self.heads, self.hs).transpose(1, 2)
        v = self.v(xv).view(b, c, self.heads, self.hs).transpose(1, 2)
        r = ((q @ k.transpose(-1, -2)) * decay) @ v  # [B, H, C, hs]
        r = r.transpose(1, 2).reshape(b * c * self.heads, self.hs)
        # GroupNorm(num_groups=H) per (token, head) row, affine of length hs.
        r = F.group_norm(r.unsqueeze(-1), self.heads, eps=1e-6).squeeze(-1)
        r = (r * self.gn_scale + self.gn_bias).view(b, c, d)
        return self.o(F.silu(self.g(xk)) * r)


def decay_matrices(kappa, resets, n_agents, causal):
    """[B, H, C, C] token decay: kappa^(t-s) within an episode, 0 across resets."""
    b, t = resets.shape
    steps = torch.arange(t)
    diff = (steps[:, None] - steps[None, :]).float()
    # episode id per step: a reset starts a new episode
    ep = torch.cumsum(resets, dim=1)  # [B, T]
    same = (ep[:, :, None] == ep[:, None, :]) & (diff >= 0)
    gamma = kappa.view(1, -1, 1, 1) ** diff.clamp(min=0)  # [1, H, T, T]
    gamma = gamma * same[:, None].float()
    m = gamma.repeat_interleave(n_agents, dim=2).repeat_interleave(n_agents, dim=3)
    if causal:
        c = t * n_agents
        m = m * torch.tril(torch.ones(c, c))
    return m


class Head(nn.Module):
    def __init__(self, dim, out):
        super().__init__()
        self.hidden = nn.Linear(dim, dim)
        self.norm = RMSNorm(dim)
        self.out = nn.Linear(dim, out)

    def forward(self, x):
        return self.out(self.norm(F.gelu(self.hidden(x), approximate="tanh")))


class Sable(nn.Module):
    def __init__(self, obs, actions, dim, heads=4, bins=51, scaling=0.8, run_ffn=True,
                 q_head=True):
        super().__init__()
        self.actions, self.bins, self.run_ffn = actions, bins, run_ffn
        self.obs_norm = RMSNorm(obs)
        self.obs_proj = nn.Linear(obs, dim, bias=False)
        self.enc_norm = RMSNorm(dim)
        self.enc_msr = MSR(dim, heads, scaling)
        self.enc_n1, self.enc_n2 = RMSNorm(dim), RMSNorm(dim)
        self.enc_ffn = SwiGLU(dim)
        self.act_proj = nn.Linear(actions + 1, dim, bias=False)
        self.dec_norm = RMSNorm(dim)
        self.dec_self, self.dec_cross = MSR(dim, heads, scaling), MSR(dim, heads, scaling)
        self.dec_n1, self.dec_n2, self.dec_n3 = RMSNorm(dim), RMSNorm(dim), RMSNorm(dim)
        self.dec_ffn = SwiGLU(dim)
        self.policy = Head(dim, actions)
        self.q = Head(dim, actions * bins) if q_head else None

    def ffn(self, f, x):
        return x + f(x) if self.run_ffn else x

    def forward(self, obs, actions, resets):
        b, t, n, o = obs.shape
        c = t * n
        enc_decay = decay_matrices(self.enc_msr.kappa, resets, n, causal=False)
        dec_decay = decay_matrices(self.dec_self.kappa, resets, n, causal=True)
        e = F.gelu(self.obs_proj(self.obs_norm(obs.view(b, c, o))), approximate="tanh")
        x = self.enc_norm(e)
        x1 = self.enc_n1(x + self.enc_msr(x, x, x, enc_decay))
        rep = self.enc_n2(self.ffn(self.enc_ffn, x1))
        # shifted action tokens: start token at agent 0, else previous agent's action
        onehot = F.one_hot(actions.view(b, c), self.actions + 1).float()
        onehot = torch.roll(onehot, 1, dims=1)
        tokens = torch.zeros_like(onehot)
        tokens[..., 1:] = onehot[..., :-1]
        tokens = tokens.view(b, t, n, -1)
        tokens[:, :, 0] = 0
        tokens[:, :, 0, 0] = 1
        u = self.dec_norm(F.gelu(self.act_proj(tokens.view(b, c, -1)), approximate="tanh"))
        r = self.dec_n1(u + self.dec_self(u, u, u, dec_decay))
        cr = self.dec_cross(r, rep, r, dec_decay)
        y = self.dec_n2(rep + cr)
        u = self.dec_n3(self.ffn(self.dec_ffn, y))
        q = None if self.q is None else self.q(u).view(b, t, n, self.actions, self.bins)
        return self.policy(u).view(b, t, n, -1), q


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--embed", type=int, default=64)
    ap.add_argument("--batch", type=int, default=480)
    ap.add_argument("--seq", type=int, default=20)
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--obs", type=int, default=66)
    ap.add_argument("--actions", type=int, default=5)
    ap.add_argument("--algo", choices=["bc", "cql"], default="bc")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--profile", help="write a profiler Chrome trace of the timed updates")
    ap.add_argument("--work", choices=["equal", "full"], default="equal",
                    help="equal: skip the zero SwiGLU, no Q head in BC (as the C++ trainer)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(args.threads)
    torch.manual_seed(0)
    equal = args.work == "equal"
    kw = dict(run_ffn=not equal, q_head=not (equal and args.algo == "bc"))
    net = Sable(args.obs, args.actions, args.embed, **kw)
    params = sum(p.numel() for p in net.parameters())
    skipped = sum(p.numel() for m in (net.enc_ffn, net.dec_ffn) for p in m.parameters()) \
        if equal else 0
    target = Sable(args.obs, args.actions, args.embed, **kw) if args.algo == "cql" else None
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    b, t, n, a = args.batch, args.seq, args.agents, args.actions
    obs = torch.randn(b, t, n, args.obs)
    actions = torch.randint(0, a, (b, t, n))
    legal = torch.ones(b, t, n, a, dtype=torch.bool)
    rewards = torch.rand(b, t)
    resets = (torch.rand(b, t) < 0.05).float()
    centres = torch.linspace(-20, 20, 51)

    def update():
        logits, q_logits = net(obs, actions, resets)
        if args.algo == "bc":
            logits = logits.masked_fill(~legal, -3.4e38)
            loss = F.cross_entropy(logits.reshape(-1, a), actions.reshape(-1))
        else:
            q = (q_logits.softmax(-1) * centres).sum(-1)  # [B, T, N, A]
            with torch.no_grad():
                _, tq_logits = target(obs, actions, resets)
                tq = (tq_logits.softmax(-1) * centres).sum(-1)
                best = q.argmax(-1, keepdim=True)
                boot = tq.gather(-1, best).squeeze(-1)[:, 1:]
                y = rewards[:, :-1, None] + 0.99 * (1 - resets[:, 1:, None]) * boot
                # HL-Gauss target probabilities
                edges = torch.linspace(-20, 20, 52)
                sigma = 0.75 * (40 / 51)
                cdf = torch.special.ndtr((edges - y.unsqueeze(-1).clamp(-20, 20)) / sigma)
                probs = cdf[..., 1:] - cdf[..., :-1]
                probs = probs / probs.sum(-1, keepdim=True)
            chosen = q_logits[:, :-1].gather(
                3, actions[:, :-1, :, None, None].expand(-1, -1, -1, 1, 51)).squeeze(3)
            td = -(probs * chosen.log_softmax(-1)).sum(-1).mean()
            cql = (torch.logsumexp(q, -1) - q.gather(-1, actions[..., None]).squeeze(-1)).mean()
            loss = td + 10.0 * cql
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
        opt.step()
        if target is not None:
            with torch.no_grad():
                for p, tp in zip(net.parameters(), target.parameters()):
                    tp.mul_(0.995).add_(p, alpha=0.005)
        return float(loss)

    for _ in range(args.warmup):
        update()
    times = []
    prof = torch.autograd.profiler.profile() if args.profile else None
    if prof:
        prof.__enter__()
    for _ in range(args.iters):
        start = time.perf_counter()
        update()
        times.append(time.perf_counter() - start)
    if prof:
        prof.__exit__(None, None, None)
        prof.export_chrome_trace(args.profile)
    times.sort()
    print(json.dumps({"peer": "pytorch-python", "torch": torch.__version__, "algo": args.algo,
                      "embed": args.embed, "batch": b, "seq": t, "agents": n,
                      "threads": torch.get_num_threads(),
                      "interop_threads": torch.get_num_interop_threads(),
                      "work": args.work, "params": params, "exec_params": params - skipped,
                      "ms_per_update_mean": 1e3 * sum(times) / len(times),
                      "ms_per_update_min": 1e3 * times[0],
                      "ms_per_update_median": 1e3 * times[len(times) // 2]}))


if __name__ == "__main__":
    main()
