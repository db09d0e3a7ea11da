# A campaign on a KubeRay cluster: a RayJob whose entrypoint is `python -m rsm_sweeps run`
# with --address auto (the job runs on the cluster's head; each trial is a Ray task of one
# CPU on any worker). The image holds the rsm-hil binary, the repository (config/,
# sweeps/) and `pip install -r sweeps/requirements.txt`; the campaign volume holds the trial
# list and receives the results file (sorted by index, resumable: resubmitting the job
# runs only the missing trials).
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: rsm-sweep
spec:
  entrypoint: >-
    python -m rsm_sweeps run /campaign/trials.jsonl --address auto
    --out /campaign/results.jsonl --binary /opt/rsm-hil/rsm-hil
  shutdownAfterJobFinishes: true
  rayClusterSpec:
    rayVersion: "2.61.0"
    headGroupSpec:
      rayStartParams: { num-cpus: "0" }   # the head schedules, workers simulate
      template:
        spec:
          containers:
            - name: ray-head
              image: rsm-hil-ray:latest   # your image: Ray 2.61.0, rsm-hil, the repository
              env:
                - { name: PYTHONPATH, value: /opt/rsm-hil/sweeps }
              volumeMounts: [{ name: campaign, mountPath: /campaign }]
          volumes:
            - { name: campaign, persistentVolumeClaim: { claimName: rsm-campaign } }
    workerGroupSpecs:
      - groupName: sim
        replicas: 8
        rayStartParams: {}
        template:
          spec:
            containers:
              - name: ray-worker
                image: rsm-hil-ray:latest
                resources:
                  requests: { cpu: "4", memory: 4Gi }
                  limits: { cpu: "4", memory: 4Gi }
                volumeMounts: [{ name: campaign, mountPath: /campaign }]
            volumes:
              - { name: campaign, persistentVolumeClaim: { claimName: rsm-campaign } }
