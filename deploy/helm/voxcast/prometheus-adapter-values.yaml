# Values for the prometheus-community/prometheus-adapter chart: the rule that serves voxcast's render queue
# depth to the HPA as the custom metric `voxcast_render_queue_depth` (per pod).
#   helm install prometheus-adapter prometheus-community/prometheus-adapter -f prometheus-adapter-values.yaml
# Prometheus must scrape the pods; the chart annotates them with prometheus.io/scrape, port and path.
rules:
  default: false
  custom:
    - seriesQuery: 'voxcast_render_queue_depth{namespace!="",pod!=""}'
      resources:
        overrides:
          namespace: {resource: namespace}
          pod: {resource: pod}
      name:
        matches: "^voxcast_render_queue_depth$"
        as: "voxcast_render_queue_depth"
      # the gauge is sampled at each scrape; a minute's average keeps the HPA from chasing single bursts
      metricsQuery: 'avg_over_time(<<.Series>>{<<.LabelMatchers>>}[1m])'
