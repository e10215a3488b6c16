# Worker processes on this machine (core/executors/): localize's queries are spread over them, each
# worker forked with the components already built and one thread for torch/OpenCV/faiss.
# workers: auto = one per core this process may use (fewer when there are fewer than 2 queries per worker) | N
name: local
workers: auto
