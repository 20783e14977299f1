# expect: mapping
- just
- a
- list
