<?xml version='1.0' encoding='UTF-8'?>
<nodes>
  <node id="J3_3" x="35.00" y="35.00" type="priority" />
  <node id="E3_in" x="0.00" y="35.00" />
  <node id="E3_out" x="70.00" y="35.00" />
  <node id="S3_in" x="35.00" y="70.00" />
  <node id="S3_out" x="35.00" y="0.00" />
</nodes>
