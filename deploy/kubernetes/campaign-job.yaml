# One campaign as a Kubernetes indexed Job: pod I (JOB_COMPLETION_INDEX) flies shard I of
# `completions` (`sim campaign --shard auto/N`) and writes its part file to a volume all
# pods share; then `px4-cas sim merge /parts --json` (e.g. a second Job on the same volume)
# gives the campaign's report, identical to a single-process run.
# Keep the N in --shard auto/N equal to `completions`. The image is any image with the
# px4-cas binary on PATH (it links only glibc, libm and libgcc_s, which a debian:12-slim
# base has). Its arguments are run per index by tests/suite/campaign_shards.rs; the manifest
# itself has not been applied to a cluster (no Kubernetes on our machines); the Slurm path
# is tested on a real Slurm (scripts/slurm/campaign-test.sh).
apiVersion: batch/v1
kind: Job
metadata:
  name: px4-cas-campaign
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimit: 4
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: px4-cas:0.1.0
          command: ["px4-cas"]
          args:
            - sim
            - campaign
            - --scenario=random
            - --controller=mcvi
            - --encounters=1000000000
            - --seed=2026
            - --shard=auto/16
            - --out=/parts
            - --json
          resources:
            requests: { cpu: "2", memory: 64Mi }
            limits: { memory: 128Mi }
          volumeMounts:
            - { name: parts, mountPath: /parts }
      volumes:
        - name: parts
          persistentVolumeClaim:
            claimName: px4-cas-campaign-parts
