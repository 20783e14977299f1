# expect: 
name: x
env: lbf
train_tasks:
	pool: [8x8-2p-2f]
