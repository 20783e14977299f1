# expect: 
name: x
env: [lbf
algorithms: [bc]
