# Serving on GPU nodes, one GPU per replica: kubectl apply -k deploy/k8s/serving/gpu
# Needs the NVIDIA device plugin (or GPU operator) so nodes advertise nvidia.com/gpu.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../base
images:
  - name: omniskel
    newName: registry.example.com/omniskel
    newTag: 0.1.0-cuda
configMapGenerator:
  - name: omniskel-config
    behavior: merge
    literals:
      # cuda, not auto: a pod whose GPU is missing fails to start instead of quietly serving at CPU speed.
      - OMNISKEL_DEVICE=cuda
      # GPU-sized batches: 64 clips of up to 9.8 s (196 frames each), the batch the issue's goal of 500
      # generations per second is stated at; the CPU's budget is 1,600 frames. Confirm on the target card with
      # `make bench-gpu` (its serve figures run at this batch size) before raising or lowering them.
      - OMNISKEL_MAX_BATCH_SIZE=64
      - OMNISKEL_MAX_FRAMES_PER_BATCH=12544
      # room for a full batch to wait behind the running one (the base's 64 would refuse the 65th request)
      - OMNISKEL_MAX_QUEUE=128
patches:
  - path: gpu-resources.yaml
