# expect: unknown task
name: corpus
env: lbf
algorithms: [bc]
seeds: [0]
train_tasks: [8x8-2p-2f, bogus-task]
