# Headless: the StatefulSet's stable name; the serving pods reach it as omniskel-redis:6379 (OMNISKEL_STORE).
apiVersion: v1
kind: Service
metadata:
  name: omniskel-redis
spec:
  clusterIP: None
  ports:
    - name: redis
      port: 6379
      targetPort: redis
