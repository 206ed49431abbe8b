<rts.PhysicalGameState width="7" height="7">
  <terrain>0000000000000000000000000000000000000000000000000</terrain>
  <players>
    <rts.Player ID="0" resources="5"/>
    <rts.Player ID="1" resources="5"/>
  </players>
  <units>
    <rts.units.Unit type="Resource" ID="1" player="-1" x="3" y="3" resources="1" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="2" player="0" x="3" y="2" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Worker" ID="3" player="0" x="3" y="4" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Light" ID="4" player="1" x="4" y="3" resources="0" hitpoints="4"/>
    <rts.units.Unit type="Base" ID="5" player="1" x="6" y="6" resources="0" hitpoints="10"/>
  </units>
</rts.PhysicalGameState>
