# A campaign as a Kubernetes Indexed Job: pod i runs trial i with `rsm-hil sweep run
# --index $JOB_COMPLETION_INDEX` into its own results file on a shared volume. Plan first
# (completions = the number of trials, `grep -c . trials.jsonl`), copy trials.jsonl to the
# volume, `kubectl apply -f` this file; merge when the Job completes:
#
#   cat /campaign/results/results-*.jsonl > results.jsonl
#   rsm-hil sweep run /campaign/trials.jsonl --jobs 4 --out results.jsonl   # sorts, fills gaps
#
# The image holds the rsm-hil binary and the repository's config/ (and sweeps/examples/data/
# for the mismatch study) at the paths the trial list names (it stores absolute paths:
# plan inside the image, e.g. `kubectl run` with the same image, or mount the work tree at
# the same path). For short trials, run a chunk per pod as sweeps/examples/slurm-array.sbatch does.
apiVersion: batch/v1
kind: Job
metadata:
  name: rsm-sweep
spec:
  completionMode: Indexed
  completions: 576
  parallelism: 32
  backoffLimitPerIndex: 2   # Kubernetes >= 1.29; a failed index is retried on its own
  maxFailedIndexes: 10
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: trial
          image: rsm-hil:latest   # your image with the binary and config/
          command: ["sh", "-c"]
          args:
            - >-
              mkdir -p /campaign/results &&
              rsm-hil sweep run /campaign/trials.jsonl
              --index "$JOB_COMPLETION_INDEX"
              --out "/campaign/results/results-$JOB_COMPLETION_INDEX.jsonl"
          resources:
            requests: { cpu: "1", memory: 512Mi }
            limits: { cpu: "1", memory: 1Gi }
          volumeMounts:
            - { name: campaign, mountPath: /campaign }
      volumes:
        - name: campaign
          persistentVolumeClaim:
            claimName: rsm-campaign   # ReadWriteMany, holds trials.jsonl and results/
