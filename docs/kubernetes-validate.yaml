# `hymes validate` in shards on Kubernetes: an Indexed Job (one pod per shard), then a Job that
# merges the shards' reports. The Slurm version of the same is in the README ("Validating
# candidates in CI") and runs in the test command; THIS FILE IS WRITTEN, NOT RUN: no cluster
# has applied it. Check it against your cluster (`kubectl apply --dry-run=server -f ...`).
#
# Assumed: an image with `hymes` on PATH and ONNX Runtime (ORT_DYLIB_PATH set, or the library
# where scripts/setup-onnxruntime puts it), and a ReadWriteMany volume that holds the candidate
# at /data/cand.wasm (copy it in first) and gets the reports.
#
#   kubectl apply -f docs/kubernetes-validate.yaml -l hymes.dev/step=validate
#   kubectl wait --for=condition=complete --timeout=2h job/hymes-validate
#   kubectl apply -f docs/kubernetes-validate.yaml -l hymes.dev/step=merge
#   kubectl logs job/hymes-merge          # the verdict; report.json and report.xml in the volume
#
# A Job has no "after that Job" of its own, hence the wait. Shards are 1-based
# (`--shard I/N`), Kubernetes' completion index 0-based: shard = index + 1. Keep `completions`
# and N (SHARDS) equal.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hymes-validate
  labels: { hymes.dev/step: validate }
spec:
  accessModes: [ReadWriteMany]
  resources: { requests: { storage: 1Gi } }
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hymes-validate
  labels: { hymes.dev/step: validate }
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  # A pod that could not run its shard (exit 2: `hymes validate` could not run) is retried.
  backoffLimit: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: ghcr.io/your-lab/hymes:latest   # yours: hymes and ONNX Runtime inside
          env:
            - { name: SHARDS, value: "8" }
          command: [bash, -c]
          # Exit status 1 is a verdict (a check failed in this shard), not a failed pod: the
          # merged report decides. Exit 2 (could not run) fails the pod, which is retried.
          args:
            - |
              mkdir -p /data/shards
              i=$((JOB_COMPLETION_INDEX + 1))
              hymes validate /data/cand.wasm --tasks all --shard "$i/$SHARDS" --report "/data/shards/$i.json"
              code=$?
              [ "$code" -le 1 ]
          resources: { requests: { cpu: "2", memory: 2Gi } }
          volumeMounts: [{ name: work, mountPath: /data }]
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: hymes-validate }
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hymes-merge
  labels: { hymes.dev/step: merge }
spec:
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: ghcr.io/your-lab/hymes:latest
          # Exit 0 all checks passed, 1 a check failed, 2 a shard is missing, duplicated or
          # foreign (named on stderr).
          command: [bash, -c, "hymes merge /data/shards/*.json --report /data/report.json --junit /data/report.xml"]
          volumeMounts: [{ name: work, mountPath: /data }]
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: hymes-validate }
